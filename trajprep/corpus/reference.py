"""The records as Python objects, built step by step like the paper's code (slow; the oracle).

:mod:`trajprep.corpus.assemble` writes the same bytes without building any record object; the tests
check it against :func:`reference_lines` (``json.dumps(round_floats(record))``) on the golden inputs
and on random ones. Use this module to read how a record is made, not to export a corpus.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence

import numpy as np

from trajprep import prompts
from trajprep.corpus.augment import Augmentations, augmentations
from trajprep.corpus.inputs import PhaseInput
from trajprep.corpus.variants import Variant

RECORD_KEYS: tuple[str, ...] = (
    "id", "type", "scene", "frame", "n_ped", "ped_id", "non_linear_ped", "obs_traj", "pred_traj", "observation", "forecast",
)


def round_floats(o: object) -> object:
    """Every float rounded to 6 decimals, recursively (the paper's serialisation step)."""
    if isinstance(o, float):
        return round(o, 6)
    if isinstance(o, dict):
        return {k: round_floats(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [round_floats(x) for x in o]
    return o


def augment(obs: np.ndarray, pred: np.ndarray, a: int, aug: Augmentations, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One augmentation of a prompt set's (m, obs_len, 2) and (m, pred_len, 2) arrays, in the paper's order."""
    obs, pred = obs.copy(), pred.copy()
    obs += aug.shift[a][None, None, :]  # in place: float32 stays float32, int32 stays int32
    pred += aug.shift[a][None, None, :]
    if aug.flip[a]:
        obs, pred = -obs + centre[None, None, :], -pred + centre[None, None, :]
    if aug.swap[a]:
        obs, pred = obs[:, :, [1, 0]], pred[:, :, [1, 0]]
    if aug.reverse[a]:
        full = np.concatenate([obs, pred], axis=1)[:, ::-1]
        obs, pred = full[:, : obs.shape[1]], full[:, obs.shape[1] :]
    return obs, pred


def reference_records(phase: PhaseInput, variant: Variant, captions: Sequence[str] | None, labels: object | None = None) -> Iterator[dict]:
    """Every record of one file, in file order (all forecast records, then each other type)."""
    w = phase.windows
    coords = phase.coordinates(variant.units)
    obs_len, pred_len = w.obs_len, w.pred_len
    aug = augmentations(phase.train)
    scene_of = phase.target_scene
    frame = np.repeat(w.frame, w.n_ped)
    n_ped = np.repeat(w.n_ped, w.n_ped)
    ped_id = w.ped_index
    units = variant.units

    def base(kind: str, i: int, p: int) -> dict:
        return {
            "id": i,
            "type": kind,
            "scene": phase.scenes[scene_of[p]].scene,
            "frame": int(frame[p]),
            "n_ped": int(n_ped[p]),
            "ped_id": int(ped_id[p]),
            "non_linear_ped": bool(w.non_linear[p]),
        }

    def prompt_arrays(p: int) -> tuple[np.ndarray, np.ndarray]:
        members = phase.prompts.members[p, : phase.prompts.size[p]]
        traj = coords.traj[members]
        return traj[:, :obs_len], traj[:, obs_len:]

    for kind in variant.tasks:
        count = 0
        for p in range(w.num_peds):
            obs, pred = prompt_arrays(p)
            caption = captions[scene_of[p]] if captions is not None else None  # only variants with captions use it
            if kind == "forecast":
                for a in range(aug.count):
                    o, f = augment(obs, pred, a, aug, coords.flip_centre[scene_of[p]])
                    context = prompts.traj_context([prompts.traj_text(x, units) for x in o], obs_len)
                    if variant.context:
                        context = context + " " + caption
                    record = base(kind, count, p)
                    record["obs_traj"] = o[0].tolist()
                    record["pred_traj"] = f[0].tolist()
                    record["observation"] = prompts.question_prompt(kind, context, pred_len=pred_len)
                    record["forecast"] = prompts.forecast_answer(prompts.traj_text(f[0], units), pred_len=pred_len)
                    count += 1
                    yield record
                continue
            context = caption + " " + prompts.traj_context([prompts.traj_text(x, units) for x in obs], obs_len)
            if kind == "destination":
                answer = prompts.destination_answer(prompts.point_text(pred[0, -1], units), pred_len=pred_len)
            elif kind == "direction":
                answer = prompts.direction_answer(int(labels.direction[p]))
            else:
                answer = prompts.relation_answer(kind, int(getattr(labels, kind)[p]))
            record = base(kind, count, p)
            record["obs_traj"] = obs[0].tolist()
            record["pred_traj"] = pred[0].tolist()
            record["observation"] = prompts.question_prompt(kind, context, pred_len=pred_len)
            record["forecast"] = answer
            count += 1
            yield record


def reference_lines(phase: PhaseInput, variant: Variant, captions: Sequence[str] | None, labels: object | None = None) -> Iterator[str]:
    """The file's lines: ``json.dumps(round_floats(record)) + "\\n"``."""
    for record in reference_records(phase, variant, captions, labels):
        yield json.dumps(round_floats(record)) + "\n"
