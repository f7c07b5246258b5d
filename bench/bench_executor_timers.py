"""Timer rate and gaps under rclpy's two executors, side by side.

What it backs: flexarm_ros/nodes/common.py (``_executor_for``) spins SingleThreadedExecutor on the wall
clock, where the plant's physics and the controller's watchdog are timers, because EventsExecutor's
timers were seen to run late. One bare node per case with a single timer whose callback only appends
a timestamp, spun with ``spin_once`` for ``--seconds``; the cases (two executors x two rates) run
``--rounds`` times, interleaved, each row with the load average after it.
Run: .venv/bin/python bench/bench_executor_timers.py [--seconds 3] [--rounds 2]
Sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a domain of its own before rclpy starts.
"""

import argparse
import os
import platform
import sys
import time
from importlib import metadata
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
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    print(f"$ {' '.join([Path(sys.executable).name, *sys.argv])}")
    print(f"# bench_executor_timers: python {platform.python_version()}, rclpy {metadata.version('rclpy')}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs, load average "
          f"{', '.join(f'{v:.2f}' for v in os.getloadavg())} at the start, "
          f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, domain {os.environ['ROS_DOMAIN_ID']}")
    print("| round | executor | timer Hz | achieved Hz | gap p50 ms | gap p99 ms | gap max ms | load 1 min |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|")
    achieved_by = {}
    for round_ in range(1, args.rounds + 1):
        for rate in (200.0, 500.0):
            for name, executor_type in (("SingleThreaded", SingleThreadedExecutor), ("Events", EventsExecutor)):
                achieved, p50, p99, worst = measure(executor_type, rate, args.seconds)
                achieved_by.setdefault((name, rate), []).append(achieved)
                print(f"| {round_} | {name} | {rate:.0f} | {achieved:.1f} | {p50:.2f} | {p99:.2f} | {worst:.2f} | "
                      f"{os.getloadavg()[0]:.2f} |", flush=True)
    for rate in (200.0, 500.0):
        single, events = (float(np.median(achieved_by[(n, rate)])) for n in ("SingleThreaded", "Events"))
        print(f"{rate:.0f} Hz, median achieved over {args.rounds} round(s): SingleThreaded {single:.1f} Hz, "
              f"Events {events:.1f} Hz (Events - SingleThreaded {events - single:+.1f} Hz)")
    print(f"load average {', '.join(f'{v:.2f}' for v in os.getloadavg())} at the end")


if __name__ == "__main__":
    main()
