"""HERMES pedestrian experiments of Forschungszentrum Jülich (Düsseldorf 2009), as crowdbotp/OpenTraj
redistributes them: ``opentraj/HERMES/Corridor-1D/uo-*.txt`` (uni-directional corridor, 25 files) and
``Corridor-2D/{bo,boa,bot}-*.txt`` (bi-directional corridor, 23 files). One file per experiment run
(one scene each, named by the file).

Each line is ``id frame x y z``: the pedestrian, the frame of the 16 fps stereo recording, and the head
position in centimetres (z is its height). The rate and unit are the experiments' own definition (the
release README: "frame rate is 1/16s", positions in cm; the Jülich documentation of the HERMES runs).
Metres are ``(x, y) / 100`` in the experiment's own frame (x along the corridor, z up); OpenTraj's
loader also divides by 100 and then swaps x and y, a reflection that mirrors every walk (left becomes
right), which trajprep does not do. Every row is checked (5 numbers, integral id and frame, no
duplicated (frame, id), frames of an id never going backwards): :class:`~trajprep.errors.InputFormatError`
naming the file, the line and the value.

Resampling: 0.4 s is 6.4 frames at 16 fps, so each track is interpolated linearly on the multiples
of 0.4 s inside it (:func:`~trajprep.readers.resample.resample_clock`), never across a gap of more
than ``max_gap_s`` (0.8 s; the recordings have none) and never extrapolated. The track convention
(docs/data-layout.md): ``frame`` counts ticks of an 80 Hz clock (5 per recording frame, so every
0.4 s instant is a whole tick, 32 apart; ``time_s = frame / 80`` exactly; the recording's frame is
``frame / 5``), scene metadata ``frame_clock`` and ``resampling`` record it. Agent ids are
``id * 1000 + piece`` (the pieces of a track cut at a gap; with the recordings' continuous tracks
every piece is 0, so ``agent_id // 1000`` is the file's id).

No pixel coordinates: ``H.txt`` (``[[0, 100, 200], [100, 0, 800], [0, 0, 1]]``, metres to a drawing's
pixels with x and y swapped) is OpenTraj's display mapping for its corridor sketches, and
``reference.png`` (640x480) is one camera's perspective view of one bottleneck run: neither maps the
experiments' coordinates onto an image.

Split ``hermes-families`` (folds ``1d`` and ``2d``): test on every run of one family (the
uni-directional ``uo`` or the bi-directional ``bo``/``boa``/``bot`` runs), train and validate on the
other family, every fifth of its runs (in file order) for val: no run is in two phases, and the test
flow type is never seen in training.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from trajprep.errors import DataRootError, SplitError
from trajprep.readers.base import Reader, ReaderOptions, SceneRecord, SplitPart, SplitSpec, Tracks, existing_inputs
from trajprep.readers.resample import cut_metadata, frame_clock, resample_clock, resampling_metadata
from trajprep.readers.text import check_frame_range, check_track_order, integer_column, parse_numeric_table

if TYPE_CHECKING:
    from trajprep.store import TrackStore

BASE = Path("opentraj") / "HERMES"
FPS = 16.0
METRES_PER_UNIT = 0.01  # centimetres
FAMILIES = {"1d": "Corridor-1D", "2d": "Corridor-2D"}  # fold -> folder
VAL_EVERY = 5  # of the training family's runs, every fifth (the 5th, 10th, ...) is val
STEP_S = 0.4
CLOCK = frame_clock(FPS, STEP_S)  # 80 Hz: 0.4 s is 6.4 recording frames, 32 ticks

_FILE = re.compile(r"(uo|bo|boa|bot)-[0-9a-z-]+\.txt")


def experiment_files(data_root: Path) -> list[tuple[str, str, Path]]:
    """(family fold, scene, path) of every run, family by family, files sorted by name."""
    found = []
    for fold, folder in FAMILIES.items():
        directory = data_root / BASE / folder
        if not directory.is_dir():
            raise DataRootError(f"{directory}: missing HERMES folder")
        runs = sorted(p for p in directory.iterdir() if _FILE.fullmatch(p.name))
        if not runs:
            raise DataRootError(f"{directory}: no HERMES run file (uo-*.txt, bo-*.txt, ...)")
        found += [(fold, p.stem, p) for p in runs]
    return found


def read_run(path: Path, max_abs: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(id, frame, metres (N, 2), line) of one run file, sorted by (id, frame)."""
    values, lines = parse_numeric_table(path, 5, integral_cols=(0, 1), bounded_cols=(2, 3, 4), max_abs=max_abs)
    agents = integer_column(path, values, lines, 0, "pedestrian id")
    frames = integer_column(path, values, lines, 1, "frame")
    check_frame_range(path, frames, lines)
    check_track_order(path, frames, agents, lines)
    order = np.lexsort((frames, agents))
    return agents[order], frames[order], values[order, 2:4] * METRES_PER_UNIT, lines[order]


def family_parts(store: TrackStore, fold: str, phase: str) -> list[SplitPart]:
    """Split ``hermes-families``: test on family ``fold``, train/val on the other (module docstring)."""
    if fold not in FAMILIES:
        raise SplitError(f"hermes-families has folds {', '.join(FAMILIES)} (got {fold!r})")
    if phase not in ("train", "val", "test"):
        raise SplitError(f"hermes-families has phases train, val, test (got {phase!r})")
    runs = store.scenes(HermesReader.name)  # store order: family by family, files by name
    if phase == "test":
        chosen = [r.scene for r in runs if r.metadata["family"] == fold]
    else:
        other = [r.scene for r in runs if r.metadata["family"] != fold]
        chosen = [s for i, s in enumerate(other) if ((i + 1) % VAL_EVERY == 0) == (phase == "val")]
    return [SplitPart(HermesReader.name, s, "all") for s in chosen]


@dataclass(frozen=True)
class HermesOptions(ReaderOptions):
    max_gap_s: float = 0.8  # a longer gap between two samples of a track is never interpolated across


class HermesReader(Reader):
    """One scene per run file, metres at 2.5 Hz (module docstring)."""

    name = "hermes"
    Options = HermesOptions
    options: HermesOptions
    splits = (
        SplitSpec(
            "hermes-families", "hermes", tuple(FAMILIES), ("train", "val", "test"), family_parts,
            "HERMES by experiment family: test on the 1D (uo) or the 2D (bo/boa/bot) runs, train/val on the other family's runs",
        ),
    )

    def inputs(self, data_root: Path) -> list[Path]:
        return existing_inputs([p for _, _, p in experiment_files(data_root)])

    def scenes(self, data_root: Path) -> Iterator[tuple[SceneRecord, Tracks]]:
        for fold, scene, path in experiment_files(data_root):
            agents, frames, metres, lines = read_run(path, self.options.max_abs_coordinate)
            ids, frame, grid, line, piece = resample_clock(agents, frames, metres, lines, CLOCK, max_gap_frames=self.options.max_gap_s * FPS, path=path)
            resampling = resampling_metadata("linear", 1.0 / FPS, STEP_S, self.options.max_gap_s, frames.size, frame.size)
            metadata = {
                "family": fold,
                "folder": FAMILIES[fold],
                "experiment": scene.split("-")[0],
                "units_source": "cm",
                "pixels": "none: H.txt and reference.png do not map the experiment's coordinates onto an image",
                "resampling": resampling,
                "frame_clock": CLOCK.metadata(),
                **cut_metadata(ids, piece),
                "source_line": "line of the sample at or before the row's instant",
            }
            record = SceneRecord(scene, "all", path, CLOCK.hz, CLOCK.step, "m", metadata=metadata)
            yield record, Tracks(frame, ids, grid, None, line)
