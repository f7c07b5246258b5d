"""Fast DDS shared-memory files in /dev/shm: the domains they show in use, and a run's zombies removed.

A child that died hard does not remove its own files; ``ShmGuard`` removes those of its run, never another's.
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

SHM_DIR = Path("/dev/shm")
SHM_PREFIXES = ("fastrtps_", "sem.fastrtps_", "fast_datasharing", "sem.fast_datasharing")


def _domains_in_use() -> set[int]:
    """Domains with a live Fast DDS participant on this machine (its shm port files: port = 7400 + 250 d + ...)."""
    used = set()
    for name in _shm_files():
        digits = name.split("port", 1)[1].split("_", 1)[0] if "port" in name else ""
        if digits.isdigit() and int(digits) >= 7400:
            used.add((int(digits) - 7400) // 250)
    return used


def _shm_files() -> set[str]:
    try:
        return {p.name for p in SHM_DIR.iterdir() if p.name.startswith(SHM_PREFIXES)}
    except OSError:
        return set()


def _shm_mapped_by(pids=None, fds_only: bool = False) -> set[str]:
    """Fast DDS shm files the given processes (all live ones when None) have open (and, unless fds_only, mapped)."""
    used = set()
    procs = [Path(f"/proc/{p}") for p in pids] if pids is not None else Path("/proc").iterdir()
    for proc in procs:
        if not proc.name.isdigit():
            continue
        try:
            if not fds_only:
                for line in (proc / "maps").read_text().splitlines():
                    if "/dev/shm/" in line:
                        used.add(line.rsplit("/dev/shm/", 1)[1].split(" ", 1)[0])
            for fd in (proc / "fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("/dev/shm/"):
                    used.add(target[len("/dev/shm/"):])
        except OSError:
            continue
    return {u for u in used if u.startswith(SHM_PREFIXES)}


def _segment(name: str) -> str:
    """The segment a file belongs to: ``X`` for ``X``, ``X_el`` (its owner's lock file) and ``sem.X_mutex``."""
    base = name[:-3] if name.endswith("_el") else name
    if base.startswith("sem.") and base.endswith("_mutex"):
        base = base[4:-6]
    return base


def remove_unheld() -> list[str]:
    """Remove every Fast DDS shm file whose segment no live process has open or mapped; the names removed.

    ``fastdds shm clean`` judges a segment by its ``_el`` lock file, so it leaves a port file that has none (seen:
    ``fastrtps_port7000`` and its ``sem.*_mutex``, left for two hours by a process killed hard). A segment still
    open or mapped anywhere (another run's, live) is kept. For a session's start and end, not during a run:
    reading every process's maps takes each one's mmap lock.
    """
    held = {_segment(n) for n in _shm_mapped_by()}
    return _remove(n for n in _shm_files() if _segment(n) not in held)


def _remove(names) -> list[str]:
    """Unlink these files of SHM_DIR (sorted); the names removed (one gone already, or refused, is not)."""
    removed = []
    for name in sorted(names):
        try:
            (SHM_DIR / name).unlink()
            removed.append(name)
        except OSError:
            continue
    return removed


class ShmGuard:
    """Attributes Fast DDS shm files to a run, and removes those the run leaves behind as zombies.

    A file is the run's when one of its processes held its segment's ``_el`` lock file open (sampled every
    ``period_s`` and on ``track()``) and it was not there before the run. A segment is alive while
    some process holds its ``_el`` lock file open (its owner does; peers only map the segment): this is the
    test ``fastdds shm clean`` makes. Zombie segments of the run are removed; files of other runs, even new
    ones, are never touched.
    """

    def __init__(self, pids=lambda: [os.getpid()], period_s: float = 0.5):
        self.before = _shm_files()
        self.owned: set[str] = set()
        self._pids = pids
        self._period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, name="shm-guard", daemon=True)
        self._thread.start()

    def _sample(self):
        while not self._stop.wait(self._period_s):
            self.track()

    def track(self, pids=None):
        pids = list(self._pids()) if pids is None else list(pids)
        # fds only: an owner holds its segments' _el lock files open; reading /proc/<pid>/maps instead would take
        # the process's mmap lock and stall it (measured: encoder gaps > 50 ms in the plant, 0 V blips)
        self.owned |= {_segment(n) for n in _shm_mapped_by(pids, fds_only=True)}

    def remove_zombies(self) -> tuple[set, set, list]:
        """Remove the run's segments no live process owns; (the run's files, live segments, removed names)."""
        mine = {n for n in _shm_files() - self.before if _segment(n) in self.owned}
        alive = {_segment(n) for n in _shm_mapped_by(fds_only=True) if n.endswith("_el")}
        return mine, alive, _remove(n for n in mine if _segment(n) not in alive)

    def cleanup(self) -> dict:
        self._stop.set()
        self._thread.join(timeout=2.0)
        mine, alive, removed = self.remove_zombies()
        present = mine & _shm_files()
        shared = sorted(n for n in present if _segment(n) in alive)  # e.g. a port file another run listens on
        remaining = sorted(n for n in present if _segment(n) not in alive)  # zombies that could not be removed
        return {"left_by_run": sorted(mine), "removed": removed, "remaining": remaining,
                "held_by_live_processes": shared}
