"""An external sort of a big file's rows by (agent, line), for readers that cannot hold the file.

A reader parses the file in blocks and hands each block's rows to :class:`AgentRuns` (``add``): the
block is sorted by agent (its rows are in line order already, the sort is stable) and spilled to disk
as one *run*, an Arrow IPC file in a temporary directory that the context manager creates and always
removes. Only each run's distinct agents and where their rows start are kept in memory (a run of a
block holds a few thousand agents). ``ranges`` cuts the agents into consecutive ranges of about
``max_rows`` rows; ``load`` gathers one range's rows from every run, in (agent, line) order: every
agent's rows whole, the ranges in agent order, so a reader can check and resample track by track
and yield the scene in store order.

A run is memory-mapped only while a range is read from it and unmapped before the range is
returned: the file pages a process has mapped count in its RSS, and the runs of a 50 M-row file
are ~2 GB.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import numpy as np

from trajprep.outputs import OutputWriteError

COLUMNS = ("agent", "line", "clock", "x", "y")  # a run's columns, int64 (agent, line, clock) and float64


@dataclass(frozen=True)
class _Run:
    path: Path
    rows: int
    agents: np.ndarray  # distinct agents, ascending
    starts: np.ndarray  # the first row of each


@dataclass(frozen=True)
class RangeRows:
    """The rows of one agent range, sorted by (agent, line)."""

    agents: np.ndarray
    lines: np.ndarray
    clock: np.ndarray
    xy: np.ndarray  # (N, 2)


class AgentRuns:
    """A context manager: the spill directory (under ``parent``, default the system temporary
    directory), removed with everything in it on exit, after an error too."""

    def __init__(self, parent: Path | None = None) -> None:
        self._parent = parent
        self._dir: Path | None = None
        self._runs: list[_Run] = []
        self.rows = 0

    def __enter__(self) -> "AgentRuns":
        try:
            self._dir = Path(tempfile.mkdtemp(prefix="trajprep-spill-", dir=self._parent))
        except OSError as exc:
            raise OutputWriteError(f"{self._parent or tempfile.gettempdir()}: cannot make a spill directory for a big input file: {exc.strerror or exc}") from None
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None

    @property
    def directory(self) -> Path | None:
        return self._dir

    def add(self, agents: np.ndarray, lines: np.ndarray, clock: np.ndarray, xy: np.ndarray) -> None:
        """Spill one block's rows (in line order) as a run sorted by (agent, line)."""
        import pyarrow as pa

        if agents.size == 0:
            return
        assert self._dir is not None, "AgentRuns.add outside its with block"
        order = np.argsort(agents, kind="stable")  # stable: each agent's rows stay in line order
        a = agents[order]
        uniq, starts = np.unique(a, return_index=True)
        path = self._dir / f"run-{len(self._runs):05d}.arrow"
        batch = pa.record_batch(
            [pa.array(a), pa.array(lines[order]), pa.array(clock[order]), pa.array(np.ascontiguousarray(xy[order, 0])),
             pa.array(np.ascontiguousarray(xy[order, 1]))],
            names=list(COLUMNS),
        )
        try:
            with pa.OSFile(str(path), "wb") as sink, pa.ipc.new_file(sink, batch.schema) as writer:
                writer.write_batch(batch)
        except OSError as exc:
            raise OutputWriteError(f"{path}: cannot spill a block of a big input file: {exc}") from None
        self._runs.append(_Run(path, int(a.size), uniq, starts.astype(np.int64)))
        self.rows += int(a.size)

    def ranges(self, max_rows: int) -> list[tuple[int, int]]:
        """Consecutive agent ranges ``(first, last)``, inclusive, of at most ``max_rows`` rows each
        (an agent with more rows has a range of its own): every agent in exactly one."""
        if not self._runs:
            return []
        every = np.concatenate([run.agents for run in self._runs])
        counts = np.concatenate([np.diff(np.append(run.starts, run.rows)) for run in self._runs])
        agents, inverse = np.unique(every, return_inverse=True)
        rows = np.bincount(inverse, weights=counts, minlength=len(agents)).astype(np.int64)
        cum = np.cumsum(rows)
        out, start, done = [], 0, 0
        while start < len(agents):
            end = max(int(np.searchsorted(cum, done + max_rows, side="right")), start + 1)
            out.append((int(agents[start]), int(agents[end - 1])))
            done, start = int(cum[end - 1]), end
        return out

    def load(self, first: int, last: int) -> RangeRows:
        """The rows of agents ``first..last`` from every run, in (agent, line) order."""
        import pyarrow as pa

        slices = []
        for run in self._runs:
            i0, i1 = np.searchsorted(run.agents, first, "left"), np.searchsorted(run.agents, last, "right")
            if i1 > i0:
                r1 = int(run.starts[i1]) if i1 < len(run.starts) else run.rows
                slices.append((run.path, int(run.starts[i0]), r1))
        n = sum(r1 - r0 for _, r0, r1 in slices)
        out = {name: np.empty(n, dtype=np.int64 if name in ("agent", "line", "clock") else np.float64) for name in COLUMNS}
        pos = 0
        for path, r0, r1 in slices:
            with pa.memory_map(str(path), "r") as source:
                batch = pa.ipc.open_file(source).get_batch(0)
                for i, name in enumerate(COLUMNS):
                    column = batch.column(i)
                    out[name][pos : pos + r1 - r0] = np.frombuffer(column.buffers()[1], dtype=out[name].dtype, count=r1 - r0,
                                                                    offset=(column.offset + r0) * 8)
                del batch, column
            pos += r1 - r0
        # runs are in line order and each is sorted by (agent, line): a stable sort by agent merges them
        order = np.argsort(out["agent"], kind="stable")
        return RangeRows(out["agent"][order], out["line"][order], out["clock"][order], np.column_stack([out["x"][order], out["y"][order]]))
