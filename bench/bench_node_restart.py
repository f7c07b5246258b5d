#!/usr/bin/env python3
"""Benchmark: the camera path after the tip tracker is killed (SIGKILL) and restarted, wall-clock rig.

Three variants side by side, one rig each: the killed node's shared-memory segments kept; removed
right after the kill (what ``Rig.stop(hard=True)`` does); removed, with a 2 s Fast DDS participant
lease (the default is 20 s) so the dead participant is dropped sooner. Per variant: seconds from the restart to the
first deflection the recorder sees, then the deflections per second and their age (receipt - stamp)
over the following seconds. Not a test: it measures, with the load it ran under.
Usage: bench/bench_node_restart.py [--design FILE] [--seconds 10]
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
from flexarm_ros.rig import shm  # noqa: E402

VARIANTS = (("zombies kept", False, False), ("zombies removed (Rig.stop(hard=True))", False, True),
            ("2 s lease (FASTDDS profile), zombies removed", True, True))
LEASE_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="short_lease" is_default_profile="true"><rtps><builtin><discovery_config>
    <leaseDuration><sec>2</sec><nanosec>0</nanosec></leaseDuration>
    <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
  </discovery_config></builtin></rtps></participant>
</profiles>
"""


def restart_once(out: Path, design: Path, short_lease: bool, remove_zombies: bool, seconds: float) -> dict:
    r = rig.Rig(rig.RigSettings(config="rig", design_file=str(design), clock="wall"), out)
    if short_lease:  # Fast DDS's participant lease is 20 s by default
        profile = out / "short_lease.xml"
        profile.write_text(LEASE_PROFILE)
        r.env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
    with r:
        r.wait_running(60)
        r.recorder.start_recording()
        child = r.children["tip_tracker"]
        r.stopped.add("tip_tracker")
        r.shm.track([child.popen.pid])
        os.killpg(child.popen.pid, 9)
        child.popen.wait(timeout=5)
        if remove_zombies:
            r.shm.remove_zombies()
        time.sleep(1.0)
        r.start("tip_tracker")
        t_start = time.time_ns()
        deadline = time.monotonic() + 30 + seconds
        first = None
        while time.monotonic() < deadline:
            tip = r.recorder.snapshot()["tip"]
            after = tip[tip[:, 1] > t_start]
            if first is None and len(after):
                first = (after[0, 1] - t_start) * 1e-9
                deadline = time.monotonic() + seconds
            time.sleep(0.1)
        tip = r.recorder.snapshot()["tip"]
    after = tip[(tip[:, 1] > t_start)]
    if first is None:
        return {"first_s": None, "rate_hz": 0.0, "age_ms": (float("nan"),) * 2}
    window = after[(after[:, 1] - t_start) * 1e-9 > first + 1.0]  # a second after the first, for the steady rate
    span = (window[-1, 1] - window[0, 1]) * 1e-9 if len(window) > 1 else float("nan")
    age = (window[:, 1] - window[:, 0]) * 1e-6
    return {"first_s": first, "rate_hz": (len(window) - 1) / span if span else float("nan"),
            "age_ms": (float(np.median(age)), float(np.max(age))) if len(age) else (float("nan"),) * 2}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--design")
    p.add_argument("--seconds", type=float, default=10.0)
    args = p.parse_args()
    print(f"# bench_node_restart: {platform.machine()}, {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.2f} at the start, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
          f"camera 30 Hz; zombie shm files before: {len(shm._shm_files())}")
    with tempfile.TemporaryDirectory() as tmp:
        design = Path(args.design) if args.design else Path(tmp) / "design.json"
        if not args.design:
            rig.design_from("rig", design)
        print("| variant | first deflection after restart [s] | deflections/s after | age median, max [ms] |")
        print("|---|---:|---:|---|")
        for i, (name, profile, zombies) in enumerate(VARIANTS):
            got = restart_once(Path(tmp) / f"v{i}", design, profile, zombies, args.seconds)
            first = "none in 30 s" if got["first_s"] is None else f"{got['first_s']:.2f}"
            print(f"| {name} | {first} | {got['rate_hz']:.1f} | {got['age_ms'][0]:.1f}, {got['age_ms'][1]:.1f} |")
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
