"""Everything the records of one fold and phase are made from, gathered once.

A :class:`PhaseInput` holds the windows of the phase's split parts (in the split's order), the prompt
sets (train: with the paper's seeded neighbour shuffle), each window's scene (caption, homography,
image size) and, per coordinate system, every pedestrian-window's 20 positions in the exact numeric
type the paper formats: float32 metres, or int32 quarter-resolution pixels.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from trajprep.corpus.augment import metre_flip_centre, pixel_flip_centre, world_to_quarter_pixels
from trajprep.errors import TrajprepError
from trajprep.splits import SplitPart
from trajprep.store import TrackStore
from trajprep.windows import SEGMENT_ROWS, PromptSets, WindowOptions, Windows, concat_windows, part_windows, phase_prompts, phase_segments

# The track columns the windows are made from (pixels come from the metres through the homography).
WINDOW_COLUMNS: tuple[str, ...] = ("frame", "agent_id", "x", "y")

# The paper seeds numpy's legacy RNG with 0 at the start of every train file and shuffles the
# neighbours of each target in order.


class CorpusInputError(TrajprepError):
    """The store lacks something a corpus file needs (a homography, an image size, a caption)."""


@dataclass(frozen=True)
class SceneInfo:
    """One split part's scene: what the records need besides the positions."""

    dataset: str
    scene: str
    subset: str
    homography: np.ndarray | None       # (3, 3) image pixels -> metres
    image_size: tuple[int, int] | None  # (width, height) of the scene image

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.dataset, self.scene, self.subset)


@dataclass(frozen=True)
class Coordinates:
    """Positions of every pedestrian-window in one coordinate system, with its flip centres."""

    units: str                 # "meter" | "pixel"
    traj: np.ndarray           # (P, T, 2) float32 metres or int32 pixels
    flip_centre: np.ndarray    # (S, 2) per scene: float64 metres or int32 pixels


@dataclass(frozen=True)
class PhaseInput:
    """The windows, prompt sets and scene data of one fold and phase."""

    windows: Windows
    prompts: PromptSets
    window_scene: np.ndarray            # (W,) index into ``scenes``
    scenes: tuple[SceneInfo, ...]
    train: bool
    # where the first target sits in the whole phase (a segment of it: :func:`phase_inputs`); the
    # records' ids count from it
    first_target: int = 0
    _coords: dict[str, Coordinates] = field(default_factory=dict, repr=False, compare=False)

    @property
    def num_targets(self) -> int:
        return self.windows.num_peds

    @property
    def target_scene(self) -> np.ndarray:
        """(P,) scene index of each target."""
        return self.window_scene[self.windows.window_index]

    def coordinates(self, units: str) -> Coordinates:
        """Positions in ``units`` (computed once per phase and kept)."""
        if units not in self._coords:
            self._coords[units] = make_coordinates(self, units)
        return self._coords[units]


def make_coordinates(phase: PhaseInput, units: str) -> Coordinates:
    """float32 metres as windowed, or int32 quarter pixels through each scene's homography."""
    w = phase.windows
    if units == "meter":
        centres = np.stack([metre_flip_centre(s.scene) for s in phase.scenes]) if phase.scenes else np.zeros((0, 2))
        return Coordinates("meter", w.traj, centres.astype(np.float64))
    if units != "pixel":
        raise TrajprepError(f"unknown coordinate system {units!r} (meter, pixel)")
    traj = np.zeros(w.traj.shape, dtype=np.int32)
    ped_scene = phase.target_scene
    centres = np.zeros((len(phase.scenes), 2), dtype=np.int32)
    for i, s in enumerate(phase.scenes):
        rows = np.flatnonzero(ped_scene == i)
        if rows.size == 0:
            continue
        if s.homography is None:
            raise CorpusInputError(f"{s.dataset}/{s.scene}/{s.subset}: pixel variants need a homography (none in the store)")
        centres[i] = pixel_flip_centre(s.image_size, s.scene)
        traj[rows] = world_to_quarter_pixels(w.traj[rows], s.homography)
    return Coordinates("pixel", traj, centres)


def phase_scenes(store: TrackStore, parts: Sequence[SplitPart]) -> tuple[SceneInfo, ...]:
    """Each split part's scene metadata, in order."""
    scenes = []
    for part in parts:
        meta = store.scene(part.dataset, part.scene, part.subset)
        size = None if meta.image_width is None or meta.image_height is None else (int(meta.image_width), int(meta.image_height))
        scenes.append(SceneInfo(part.dataset, part.scene, part.subset, meta.homography, size))
    return tuple(scenes)


def load_phase(
    store: TrackStore,
    parts: Sequence[SplitPart],
    *,
    train: bool,
    options: WindowOptions = WindowOptions(),
) -> PhaseInput:
    """Windows and prompt sets of ``parts`` (in order), with each part's scene metadata."""
    windows: list[Windows] = []
    window_scene: list[np.ndarray] = []
    for i, w in enumerate(part_windows(store, parts, options, columns=WINDOW_COLUMNS)):
        windows.append(w)
        window_scene.append(np.full(w.num_windows, i, dtype=np.int64))
    all_windows = concat_windows(windows)
    prompts = phase_prompts(all_windows, train=train)
    return PhaseInput(
        windows=all_windows,
        prompts=prompts,
        window_scene=np.concatenate(window_scene) if window_scene else np.zeros(0, dtype=np.int64),
        scenes=phase_scenes(store, parts),
        train=train,
    )


def phase_rows(store: TrackStore, parts: Sequence[SplitPart]) -> int:
    """Track rows the phase's scene files hold (from the store's scene table: nothing is read)."""
    return sum(int(store.scene(p.dataset, p.scene, p.subset).rows) for p in parts)


def segmented(store: TrackStore, parts: Sequence[SplitPart], max_rows: int = SEGMENT_ROWS) -> bool:
    """Whether a phase is read in segments (:func:`phase_inputs`) rather than whole
    (:func:`load_phase`): the one rule, its scenes' rows above ``max_rows``
    (:data:`trajprep.windows.SEGMENT_ROWS`). The built-in benchmarks are far below it."""
    return phase_rows(store, parts) > max_rows


def phase_inputs(
    store: TrackStore,
    parts: Sequence[SplitPart],
    *,
    train: bool,
    options: WindowOptions = WindowOptions(),
    max_rows: int = SEGMENT_ROWS,
    with_prompts: bool = True,
) -> Iterator[PhaseInput]:
    """The phase as consecutive :class:`PhaseInput` segments of ~``max_rows`` track rows
    (:func:`trajprep.windows.phase_segments`): each has the phase's whole ``scenes``, its windows'
    scenes (``window_scene``) and its ``first_target`` in the phase; prompt sets and ``track_row``
    are local to it. Concatenated they are :func:`load_phase`'s arrays bit for bit (one segment when
    the phase fits). ``with_prompts=False``: windows only (``prompts`` None), for counting."""
    scenes = phase_scenes(store, parts)
    for seg in phase_segments(store, parts, options, train=train, columns=WINDOW_COLUMNS, max_rows=max_rows, with_prompts=with_prompts):
        yield PhaseInput(
            windows=seg.windows, prompts=seg.prompts, window_scene=seg.part, scenes=scenes, train=train, first_target=seg.first_target
        )


def store_captions(store: TrackStore, scenes: Sequence[SceneInfo]) -> list[str]:
    """The caption of each scene, as `trajprep.captioning` serves it (``captions.parquet`` or the caption files).

    Only these scenes need a caption (a dataset's other scenes may have none yet). A caption is used
    only if it was made for the image bytes the store holds for the scene; otherwise
    :class:`trajprep.captioning.errors.StaleCaptionError` (a :class:`~trajprep.errors.TrajprepError`) names every
    such scene and the ``trajprep caption`` command to run, and nothing is exported.
    """
    from trajprep.captioning import scene_captions

    texts = scene_captions(store, [s.key for s in scenes])  # one read of captions.parquet, one error for all
    return [texts[s.key] for s in scenes]
