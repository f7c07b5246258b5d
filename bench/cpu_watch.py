"""CPU seconds of this process and of every process below it (worker pools), for the benchmarks.

A worker of a forkserver pool is a grandchild that this process never waits for, so
``RUSAGE_CHILDREN`` misses it; ``CpuWatch`` polls ``psutil`` for every descendant and keeps the
last CPU time seen of each (a worker's last ``period_s`` before it exits is lost).
"""

from __future__ import annotations

import threading
import time

import psutil


class CpuWatch:
    """Use as ``with CpuWatch() as w: ...``; then ``w.own_s`` and ``w.workers_s`` (pid -> CPU seconds)."""

    def __init__(self, period_s: float = 0.1):
        self.period_s, self.workers_s, self.own_s, self._before = period_s, {}, 0.0, {}
        self._me = psutil.Process()
        self._stop = threading.Event()

    def _poll(self):
        for child in self._me.children(recursive=True):
            try:
                t = child.cpu_times()
                self.workers_s[child.pid] = t.user + t.system - self._before.get(child.pid, 0.0)
            except psutil.Error:
                pass

    def _run(self):
        while not self._stop.wait(self.period_s):
            self._poll()

    def __enter__(self) -> "CpuWatch":
        self._start = time.process_time()
        self._poll()  # processes already running (a forkserver) count from now
        self._before, self.workers_s = dict(self.workers_s), {}
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.own_s = time.process_time() - self._start

    def busy(self, min_s: float = 0.5) -> list[float]:
        """The CPU seconds of each descendant that used at least ``min_s`` (the workers), largest first."""
        return sorted((s for s in self.workers_s.values() if s >= min_s), reverse=True)


def _burn(seconds: float, queue) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass
    queue.put(time.process_time())


def two_process_ceiling(seconds: float = 2.0) -> tuple[float, float]:
    """CPU seconds that 1 busy loop, then 2 side by side, got in ``seconds`` of wall time: (one, two summed).

    two / one is the most any 2-worker pool can gain over 1 worker on the machine as it is now: on an idle
    2-core machine 2, under load from other sessions less (with autogroup scheduling, a session's processes share
    one session's share of the CPUs).
    """
    import multiprocessing

    context = multiprocessing.get_context("forkserver")
    got = []
    for n in (1, 2):
        queue = context.Queue()
        procs = [context.Process(target=_burn, args=(seconds, queue)) for _ in range(n)]
        for p in procs:
            p.start()
        got.append(sum(queue.get() for _ in procs))
        for p in procs:
            p.join()
    return got[0], got[1]


def ceiling_line(seconds: float = 2.0) -> str:
    """``two_process_ceiling`` as the benchmarks print it."""
    one, two = two_process_ceiling(seconds)
    return (f"control: in {seconds:g} s of wall time 1 busy loop got {one:.2f} CPU s, 2 side by side {two:.2f} (a "
            f"ceiling of {two / one:.2f}x for any 2-worker pool on the machine as it is now; 2 on an idle one)")
