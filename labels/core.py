"""The five pseudo-labelers, vectorised over all targets of a phase.

Every labeler works on the prompt set of a target (the target, then up to 4 neighbours: see
:func:`trajprep.windows.prompt_sets`) in float32, with the same numpy operations as the paper's code
(``np.linalg.norm``, float32 ``mean`` along the same axis, a BLAS ``matmul`` for the rotation), so the
``lmtraj`` profile reproduces its labels bit for bit. Neighbour labelers group the targets by prompt-set
size, so each group is one stack of equally shaped arrays (no loop over pedestrians).

The package works on arrays only (it imports nothing from trajprep): ``windows`` is anything with
``traj`` (P, T, 2), ``obs_len`` and ``window_index`` (P,), ``prompts`` anything with ``members``
(P, MAX) and ``size`` (P,) — trajprep's ``Windows`` and ``PromptSets`` are.

>>> import numpy as np
>>> from trajprep.windows import build_windows, prompt_sets
>>> frames = np.repeat(np.arange(0, 200, 10), 2); agents = np.tile([1, 2], 20)
>>> xy = np.stack([np.repeat(np.arange(20) * 0.5, 2), np.tile([0.0, 0.5], 20)], axis=1)
>>> w = build_windows(frames, agents, xy, scene="toy")
>>> lab = compute_labels(w, prompt_sets(w))
>>> DIRECTIONS[lab.direction[0]], lab.group.tolist(), lab.mimicry.tolist()
('forward', [1, 1], [1, 1])
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from labels.thresholds import LabelError, LabelThresholds, get_profile

# The paper's answer-list order ("move forward", "move backward", "move left", "move right", "stop").
DIRECTIONS: tuple[str, ...] = ("forward", "backward", "left", "right", "stop")
FORWARD, BACKWARD, LEFT, RIGHT, STOP = range(5)
NONE = 0  # group / collision / mimicry: no neighbour ("alone", "no collision risk")


class WindowArrays(Protocol):
    """What the labelers read of a phase's windows (trajprep's ``Windows`` has these)."""

    traj: np.ndarray          # (P, T, 2) positions of every pedestrian-window
    obs_len: int
    window_index: np.ndarray  # (P,) the window of each pedestrian row


class PromptArrays(Protocol):
    """The prompt set of each target: the target, then up to 4 neighbours (trajprep's ``PromptSets``)."""

    members: np.ndarray  # (P, MAX) rows of the windows, -1 padded; members[p, 0] == p
    size: np.ndarray     # (P,)


@dataclass(frozen=True)
class LabelInput:
    """The arrays every labeler gets: float32 trajectories and the prompt sets."""

    traj: np.ndarray     # (P, T, 2) float32
    obs_len: int
    members: np.ndarray  # (P, MAX)
    size: np.ndarray     # (P,)


# A labeler: (P,) int8 codes of every target. A new one is a function of this shape (see tasks in trajprep).
Labeler = Callable[[LabelInput, LabelThresholds], np.ndarray]


@dataclass(frozen=True)
class Labels:
    """Labels of each target (rows of the windows): the destination and one code array per labeler.

    ``labels.direction`` (index into DIRECTIONS), ``labels.group`` / ``collision`` / ``mimicry``
    (prompt positions 1..4, 0 = none) and any other labeler's codes, by name.
    """

    destination: np.ndarray  # (P, 2) float32: last future position of the target
    codes: Mapping[str, np.ndarray] = field(default_factory=dict)  # label name -> (P,) int8

    def __getattr__(self, name: str) -> np.ndarray:
        codes = self.__dict__.get("codes")
        if codes is not None and name in codes:
            return codes[name]
        raise AttributeError(f"no label {name!r}")

    def __getitem__(self, name: str) -> np.ndarray:
        return self.codes[name]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.codes)

    @property
    def num_targets(self) -> int:
        return int(self.destination.shape[0])


def _norm(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over a last axis of 2, rounded as ``np.linalg.norm(v, ord=2, axis=-1)`` rounds it.

    numpy's norm is ``sqrt(add.reduce(v * v))``: one float32 rounding per square, one for the sum, one
    for the root; the same three steps written out avoid a reduction over an axis of length 2 (10x faster).
    """
    x, y = v[..., 0], v[..., 1]
    return np.sqrt(x * x + y * y)


def first_min_masked(values: np.ndarray, mask: np.ndarray, *, stable: bool) -> np.ndarray:
    """Per row: 1 + index of the smallest value where ``mask`` holds, else 0.

    This is the paper's ``for id in values.argsort(): if mask[id]: return id + 1``: without
    ``stable``, ties follow numpy's default ``argsort`` of each row, which is the same 1-D sort the
    paper applies to its (s-1,) array (``np.argsort`` along the last axis sorts every row on its
    own); with ``stable``, ties go to the lowest index.
    """
    if values.shape[-1] == 0:
        return np.zeros(values.shape[:-1], dtype=np.int8)
    if stable:
        first = np.argmin(np.where(mask, values, np.inf), axis=-1)  # argmin: first index on ties
    else:
        order = np.argsort(values, axis=-1)
        hit = np.take_along_axis(mask, order, axis=-1)
        first = np.take_along_axis(order, hit.argmax(axis=-1)[..., None], axis=-1)[..., 0]
    return np.where(mask.any(axis=-1), first + 1, NONE).astype(np.int8)


def direction_labels(x: LabelInput, th: LabelThresholds) -> np.ndarray:
    """(P,) int8 direction of each trajectory ``x.traj`` (P, T, 2) float32, relative to its heading.

    Rotate the displacements so that the heading points along +x, average the future ones and
    classify the angle of the mean: above ``backward_deg`` in magnitude backward, above ``side_deg``
    left, below ``-side_deg`` right, else forward; "stop" first when the pedestrian moves less than
    ``stop_radius``. A zero heading leaves the displacements unrotated (``arctan2(0, 0) == 0``).
    """
    traj, obs_len = x.traj, x.obs_len
    P, T, _ = traj.shape
    pred_len = T - obs_len
    f32 = np.float32
    disp = traj[:, 1:] - traj[:, :-1]  # (P, T-1, 2): disp[:, i] = step i -> i+1
    if th.paper_indices:
        # Paper quirks, kept for bit-exactness: "stop" compares step obs_len (the first future
        # point) with step pred_len (a length used as an index: 8 vs 12, not the last step); the
        # heading is taken from step obs_len-2 to obs_len, i.e. it uses a future point; the mean
        # skips the first future displacement (obs_len-1 -> obs_len).
        moved = _norm(traj[:, obs_len] - traj[:, pred_len])
        heading = traj[:, obs_len] - traj[:, obs_len - 2]
        first = obs_len
    else:
        moved = _norm(traj[:, obs_len - 1] - traj[:, T - 1])      # last observed vs last future
        heading = traj[:, obs_len - 1] - traj[:, obs_len - 2]     # last observed step only
        first = obs_len - 1                                       # all pred_len future displacements
    rot = np.arctan2(heading[:, 1], heading[:, 0])
    cos, sin = np.cos(rot), np.sin(rot)
    # The paper's matrix [[cos, sin(-rot)], [sin, cos]] applied as ``disp @ R``. matmul goes through
    # BLAS (FMA on this machine), one (T-1, 2) @ (2, 2) product per target, like the paper's call,
    # so every rotated displacement is rounded the same way. All T-1 rows are rotated, as there.
    rotation = np.empty((P, 2, 2), dtype=f32)
    rotation[:, 0, 0], rotation[:, 0, 1] = cos, np.sin(-rot)
    rotation[:, 1, 0], rotation[:, 1, 1] = sin, cos
    future = np.matmul(disp, rotation)[:, first:].mean(axis=1)  # float32, sequential over steps
    # float32 throughout, as numpy >= 2 evaluates the paper's ``arctan2(...) * 180 / np.pi``.
    angle = np.arctan2(future[:, 1], future[:, 0]) * f32(180) / f32(np.pi)
    out = np.full(P, FORWARD, dtype=np.int8)
    out[angle < -f32(th.side_deg)] = RIGHT
    out[angle > f32(th.side_deg)] = LEFT
    out[(angle < -f32(th.backward_deg)) | (angle > f32(th.backward_deg))] = BACKWARD
    out[moved < f32(th.stop_radius)] = STOP
    return out


def _by_size(x: LabelInput) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(target rows, members (K, s)) for each prompt-set size s >= 2."""
    for s in np.unique(x.size):
        if s < 2:
            continue
        rows = np.flatnonzero(x.size == s)
        yield rows, x.members[rows, :s]


def group_labels(x: LabelInput, th: LabelThresholds) -> np.ndarray:
    """The neighbour nearest on average over all steps among those within ``group_radius`` at every step."""
    out = np.zeros(x.size.shape[0], dtype=np.int8)
    for rows, members in _by_size(x):
        t = x.traj[members]                               # (K, s, T, 2)
        dist = _norm(t[:, 1:] - t[:, :1])               # (K, s-1, T)
        mask = np.all(dist < np.float32(th.group_radius), axis=-1)
        out[rows] = first_min_masked(dist.mean(axis=-1), mask, stable=th.stable_ties)
    return out


def collision_labels(x: LabelInput, th: LabelThresholds) -> np.ndarray:
    """The neighbour with the smallest future distance among those closer than ``collision_radius`` at some future step."""
    out = np.zeros(x.size.shape[0], dtype=np.int8)
    future = x.traj[:, x.obs_len:]
    for rows, members in _by_size(x):
        t = future[members]                             # (K, s, pred_len, 2)
        dist = _norm(t[:, 1:] - t[:, :1])               # (K, s-1, pred_len)
        mask = np.any(dist < np.float32(th.collision_radius), axis=-1)
        out[rows] = first_min_masked(dist.min(axis=-1), mask, stable=th.stable_ties)
    return out


def mimicry_labels(x: LabelInput, th: LabelThresholds) -> np.ndarray:
    """The neighbour whose per-step displacements differ least from the target's, below ``mimicry_radius`` on average.

    With ``still_step``, a neighbour is not a similar walker when it and the target both stand still
    (mean step length below ``still_step``): their displacements agree only because both are ~0.
    """
    out = np.zeros(x.size.shape[0], dtype=np.int8)
    disp = x.traj[:, 1:] - x.traj[:, :-1]               # (P, T-1, 2)
    still = None if th.still_step is None else _norm(disp).mean(axis=-1) < np.float32(th.still_step)
    for rows, members in _by_size(x):
        d = disp[members]                               # (K, s, T-1, 2)
        diff = _norm(d[:, 1:] - d[:, :1]).mean(axis=-1)  # (K, s-1)
        mask = diff < np.float32(th.mimicry_radius)
        if still is not None:
            mask &= ~(still[members[:, 1:]] & still[members[:, :1]])
        out[rows] = first_min_masked(diff, mask, stable=th.stable_ties)
    return out


def check_prompts(windows: WindowArrays, prompts: PromptArrays) -> None:
    """Raise :class:`LabelError` unless ``prompts`` are prompt sets of ``windows`` (target first, same window)."""
    P = int(windows.window_index.shape[0])
    members, size = prompts.members, prompts.size
    if members.ndim != 2 or members.shape[0] != P or size.shape != (P,):
        raise LabelError(f"prompt sets of {members.shape[0]} targets for windows of {P} pedestrians")
    if P == 0:
        return
    if (size < 1).any() or (size > members.shape[1]).any():
        raise LabelError(f"prompt-set sizes must be in 1..{members.shape[1]}")
    if (members[:, 0] != np.arange(P)).any():
        raise LabelError("prompt sets must start with their target (members[p, 0] == p)")
    valid = np.arange(members.shape[1])[None, :] < size[:, None]
    if ((members < 0) | (members >= P))[valid].any():
        raise LabelError("prompt-set members are not pedestrian rows of the windows")
    win = windows.window_index
    if (win[np.where(valid, members, 0)] != win[:, None])[valid].any():
        raise LabelError("a prompt set mixes pedestrians of different windows")


# The paper's four coded labels, in its order (the corpus' task registry names the same functions).
LABELERS: tuple[tuple[str, Labeler], ...] = (
    ("direction", direction_labels),
    ("group", group_labels),
    ("collision", collision_labels),
    ("mimicry", mimicry_labels),
)


# Targets per labeler call. A label depends only on its target's prompt set, whose members are in
# the target's own window, so a phase cut at window starts into blocks of about this many targets
# gives the same codes, and a labeler's gathers ((K, 5, 20, 2) float32 and its distance arrays,
# ~1.4 kB per target) stay bounded instead of growing with the phase (1.2 GB for 878 k targets).
LABEL_BLOCK = 1 << 16


def label_blocks(window_index: np.ndarray, block: int = LABEL_BLOCK) -> list[tuple[int, int]]:
    """(start, stop) target ranges of about ``block`` targets each, cut only at window starts; the
    last range is merged into the one before when it would be shorter than half a block."""
    P = int(window_index.shape[0])
    if P <= block:
        return [(0, P)]
    starts = np.flatnonzero(np.concatenate([[True], window_index[1:] != window_index[:-1]]))
    cuts = [0]
    while True:
        i = int(np.searchsorted(starts, cuts[-1] + block))
        if i >= starts.size:
            break
        cuts.append(int(starts[i]))
    if len(cuts) > 1 and P - cuts[-1] < block // 2:
        cuts.pop()
    return list(zip(cuts, cuts[1:] + [P]))


def _block_input(x: LabelInput, start: int, stop: int) -> LabelInput:
    """The labelers' input for targets ``start:stop`` (whole windows), members renumbered from 0."""
    members = x.members[start:stop]
    return LabelInput(x.traj[start:stop], x.obs_len, np.where(members >= 0, members - start, members), x.size[start:stop])


def compute_labels(
    windows: WindowArrays,
    prompts: PromptArrays,
    profile: str | LabelThresholds = "lmtraj",
    labelers: tuple[tuple[str, Labeler], ...] = LABELERS,
) -> Labels:
    """The labels of every target of ``windows`` on its prompt set, with ``profile``'s thresholds
    (the labelers run on blocks of whole windows, :func:`label_blocks`)."""
    th = get_profile(profile)
    check_prompts(windows, prompts)
    x = LabelInput(np.ascontiguousarray(windows.traj, dtype=np.float32), int(windows.obs_len), prompts.members, prompts.size)
    blocks = label_blocks(np.asarray(windows.window_index), LABEL_BLOCK)
    if len(blocks) == 1:
        codes = {name: labeler(x, th) for name, labeler in labelers}
    else:
        parts = [_block_input(x, start, stop) for start, stop in blocks]
        codes = {name: np.concatenate([labeler(part, th) for part in parts]) for name, labeler in labelers}
    return Labels(destination=x.traj[:, -1, :].copy(), codes=codes)
