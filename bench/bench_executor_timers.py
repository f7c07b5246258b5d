"""Timer rate and gaps under rclpy's two executors, side by side: why the nodes spin a SingleThreadedExecutor.

Run: .venv/bin/python bench/bench_executor_timers.py [--seconds 3]
Sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a domain of its own before rclpy starts.
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from flexarm_ros.rig import choose_domain_id  # noqa: E402

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = str(choose_domain_id())

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402


def measure(executor_type, rate_hz: float, seconds: float):
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("timer_probe", context=context)
    ticks = []
    node.create_timer(1.0 / rate_hz, lambda: ticks.append(time.monotonic()))
    executor = executor_type(context=context)
    executor.add_node(node)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    context.try_shutdown()
    gaps = np.diff(ticks) * 1e3
    return len(ticks) / seconds, np.percentile(gaps, 50), np.percentile(gaps, 99), gaps.max()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    print(f"$ {' '.join([Path(sys.executable).name, *sys.argv])}")
    print(f"python {platform.python_version()}, rclpy from {Path(rclpy.__file__).parent}, "
          f"domain {os.environ['ROS_DOMAIN_ID']}")
    print(f"{'executor':16s} {'timer Hz':>8s} {'achieved Hz':>12s} {'gap p50 ms':>11s} "
          f"{'gap p99 ms':>11s} {'gap max ms':>11s}")
    for name, executor_type in (("SingleThreaded", SingleThreadedExecutor), ("Events", EventsExecutor)):
        for rate in (200.0, 500.0):
            achieved, p50, p99, worst = measure(executor_type, rate, args.seconds)
            print(f"{name:16s} {rate:8.0f} {achieved:12.1f} {p50:11.2f} {p99:11.2f} {worst:11.2f}")


if __name__ == "__main__":
    main()
