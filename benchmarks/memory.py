"""Peak resident memory of processes, sampled from ``/proc`` (for the benchmarks' memory figures)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable


def rss_mb(pid: int) -> float:
    """Resident set size of ``pid`` in MB (0 if it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as handle:
            for line in handle:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


class PeakRss(threading.Thread):
    """Peak RSS of each process ``pids()`` names (a callable: the set may change), every ``period`` s;
    ``start()``, then ``stop.set()`` and read ``peak`` (pid -> MB)."""

    def __init__(self, pids: Callable[[], Iterable[int]], period: float = 0.05) -> None:
        super().__init__(daemon=True)
        self.pids, self.period, self.peak, self.stop = pids, period, {}, threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            for pid in self.pids():
                self.peak[pid] = max(self.peak.get(pid, 0.0), rss_mb(pid))
            time.sleep(self.period)
