#!/usr/bin/env python3
"""Benchmark: how fast the lockstep rig runs a 12 s hub step, and whether repeated runs are identical.

Runs ``flexarm_ros.rig.run(..., clock="sim")`` (the plant owning /clock) ``--runs`` times on one design, with
the nodes hosted as a process each and as one container process for plant, tracker and controller,
alternating, and prints per run the wall time of the simulated record (from unpause to the last sample), the
real-time factor, the plant's lockstep timeouts, the largest sample difference from the one-process replica
and the plant's own wall time per step (the steps that deliver a camera frame apart: the image's hop to the
tracker and the re-command on its deflection); then whether all runs' recordings (ground truth with the
voltage of every step) are equal. Target (issue 6): 12 s simulated in at most 4 s of wall time (>= 3x real
time). Not a test: it measures, with the load it ran under.
Usage: bench/bench_lockstep.py [--runs 3] [--duration 12] [--hosting processes,container] [--bag]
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

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # the rig sets its own domain for every process

from flexarm_ros import rig  # noqa: E402


def recording(summary) -> np.ndarray:
    with np.load(summary["files"]["npz"]) as f:
        return np.delete(f["ground_truth"], 1, axis=1)  # without the receipt times (wall clock)


def row(run: int, hosting: str, duration_s: float, s: dict) -> str:
    d = s["plant_diagnostics"]
    diffs = ", ".join(f"{r['max_abs_difference']:.2g}" for r in s["samples_agreement"]["samples"].values())
    return (f"| {run} | {hosting} | {duration_s:g} | {s['lockstep_wall_time_s']:.2f} | {s['real_time_factor']:.2f} | "
            f"{d.get('lockstep_timeouts_controller')}, {d.get('lockstep_timeouts_tip_tracker')} | {diffs} | "
            f"{d.get('lockstep_step_median_ms')}, {d.get('lockstep_step_mean_ms')} | "
            f"{d.get('lockstep_frame_step_median_ms')}, {d.get('lockstep_frame_step_mean_ms')} |")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--duration", type=float, default=12.0)
    p.add_argument("--install-dir", default=os.environ.get(rig.INSTALL_ENV))
    p.add_argument("--bag", action="store_true", help="record OUT/bag too, as flexarm rig does by default (a fifth "
                   "process taking every topic); off: the loop alone")
    p.add_argument("--hosting", default="processes,container",
                   help="how the nodes run, compared side by side: 'processes' (one each), 'container' (plant, "
                   "tracker and controller in one process, nodes/container.py), or both")
    args = p.parse_args()
    hostings = args.hosting.split(",")
    if not set(hostings) <= {"processes", "container"}:
        p.error(f"--hosting: processes and/or container, not {args.hosting!r}")
    print(f"# bench_lockstep (bag {'on' if args.bag else 'off'}): {platform.machine()}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f} "
          f"at the start, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    with tempfile.TemporaryDirectory() as tmp:
        design = Path(tmp) / "design.json"
        rig.design_from("rig", design)
        summaries = []
        print("| run | nodes | simulated s | wall s | x real time | timeouts (controller, tracker) "
              "| max diff theta, tip, V | step ms (median, mean) | camera-frame step ms (median, mean) |")
        print("|---:|---|---:|---:|---:|---|---|---|---|")
        for i, hosting in [(i, h) for i in range(args.runs) for h in hostings]:  # side by side, alternating
            s = rig.run("rig", duration_s=args.duration, out_dir=Path(tmp) / f"run{i}_{hosting}", design_file=design,
                        install_dir=args.install_dir, clock="sim", bag=args.bag, container=hosting == "container")
            summaries.append(s)
            print(row(i + 1, hosting, args.duration, s))
        first = recording(summaries[0])
        same = all(np.array_equal(first, recording(s)) for s in summaries[1:])
        print(f"\nall {len(summaries)} recordings identical (every sample): {same}; "
              f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
