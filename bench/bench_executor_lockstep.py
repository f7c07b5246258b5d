#!/usr/bin/env python3
"""Benchmark: the lockstep rig's 12 s step with the nodes on EventsExecutor against SingleThreadedExecutor.

What it backs: flexarm_ros/nodes/common.py (``_executor_for``) chooses EventsExecutor for nodes in
simulated time because SingleThreadedExecutor's per-wakeup cost made the lockstep run slower. This runs
``rig.run(..., clock="sim")`` (the four nodes as processes, the plant owning /clock; the same design
for every run) with every node spinning the executor named, alternately, ``--runs`` times each, and
prints per run the wall time of the simulated record (unpause to the last sample; process start-up is
not in it), the real-time factor, the plant's lockstep timeouts, the largest sample difference from the
one-process replica, and the load average; then the medians side by side.

How a node is made to spin another executor without changing the package: the runner's
``node_command`` is replaced, in this process only, by ``python -c`` that sets
``flexarm_ros.nodes.common._executor_for`` and then calls the node's ``main()``, with the node's usual
``--ros-args``. Both executors run through that same wrapper, from the source tree (PYTHONPATH), so the
only difference between the two columns is the executor.
Not a test: it measures. Usage: bench/bench_executor_lockstep.py [--runs 2] [--duration 12]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # the rig sets its own domain for every process
os.environ.pop("FLEXARM_INSTALL_DIR", None)  # the nodes from this source tree (make bench sets an install dir)
os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])

from flexarm_ros import rig  # noqa: E402
from flexarm_ros.rig import runner  # noqa: E402

WRAPPER = """\
import sys
import flexarm_ros.nodes.common as common
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
executor = {{"single": SingleThreadedExecutor, "events": EventsExecutor}}[{executor!r}]
common._executor_for = lambda node, context: executor(context=context)
print(f"bench_executor_lockstep: this node spins {{executor.__name__}}", file=sys.stderr)
from flexarm_ros.nodes import {node} as node_module
sys.exit(node_module.main())
"""
EXECUTORS = {"events": "EventsExecutor", "single": "SingleThreadedExecutor"}


def command_with(executor: str):
    def node_command(name, install_dir=None, params=None, ros_args=()):
        cmd = rig.node_command(name, None, params, ros_args)  # [python, -m, flexarm_ros.nodes.<name>, --ros-args..]
        return [sys.executable, "-c", WRAPPER.format(executor=executor, node=name), *cmd[3:]]
    return node_command


def load() -> str:
    return ", ".join(f"{v:.2f}" for v in os.getloadavg())


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=2, help="runs per executor, alternating")
    p.add_argument("--duration", type=float, default=12.0, help="simulated seconds")
    args = p.parse_args()
    print(f"$ {' '.join([Path(sys.executable).name, *sys.argv])}")
    print(f"# bench_executor_lockstep: python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} "
          f"CPUs, load average {load()} at the start, {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}")
    walls = {k: [] for k in EXECUTORS}
    with tempfile.TemporaryDirectory() as tmp:
        design = Path(tmp) / "design.json"
        rig.design_from("rig", design)
        print("| run | executor | simulated s | wall s | x real time | plant timeouts (controller, tracker) | "
              "max diff from replica (theta, tip, V) | load 1 min |")
        print("|---:|---|---:|---:|---:|---|---|---:|")
        original = runner.node_command
        try:
            for i in range(args.runs):
                for executor in EXECUTORS:
                    runner.node_command = command_with(executor)
                    s = rig.run("rig", duration_s=args.duration, out_dir=Path(tmp) / f"{executor}{i}",
                                design_file=design, install_dir=None, clock="sim")
                    walls[executor].append(s["lockstep_wall_time_s"])
                    d = s["plant_diagnostics"]
                    diffs = ", ".join(f"{r['max_abs_difference']:.2g}"
                                      for r in s["samples_agreement"]["samples"].values())
                    print(f"| {i + 1} | {EXECUTORS[executor]} | {args.duration:g} | {s['lockstep_wall_time_s']:.2f} | "
                          f"{s['real_time_factor']:.2f} | {d.get('lockstep_timeouts_controller')}, "
                          f"{d.get('lockstep_timeouts_tip_tracker')} | {diffs} | {os.getloadavg()[0]:.2f} |",
                          flush=True)
        finally:
            runner.node_command = original
    med = {k: float(np.median(v)) for k, v in walls.items()}
    print(f"\nmedian wall time of {args.duration:g} s simulated: EventsExecutor {med['events']:.2f} s, "
          f"SingleThreadedExecutor {med['single']:.2f} s ({med['single'] / med['events']:.2f}x); "
          f"load average {load()} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
