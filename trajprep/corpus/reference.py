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
from trajprep.corpus import chat as chat_form
from trajprep.corpus.augment import Augmentations, augmentations
from trajprep.corpus.chat import ChatForm
from trajprep.corpus.inputs import PhaseInput
from trajprep.corpus.layout import RECORD_KEYS, TARGET, TURN_TEXT, TURNS, context_parts, record_fields, target_values
from trajprep.corpus.variants import Variant
from trajprep.tasks import TASKS, TaskRegistry

__all__ = ["RECORD_KEYS", "augment", "reference_lines", "reference_records", "round_floats"]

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


def reference_records(
    phase: PhaseInput, variant: Variant, captions: Sequence[str] | None, labels: object | None = None, tasks: TaskRegistry = TASKS,
    chat: ChatForm | None = None,
) -> Iterator[dict]:
    """Every record of one file, in file order (all records of each task type in turn), walking
    :func:`trajprep.corpus.layout.record_fields` (the paper's record, or ``chat``'s)."""
    fields = record_fields(chat)
    w = phase.windows
    coords = phase.coordinates(variant.units)
    obs_len, pred_len = w.obs_len, w.pred_len
    aug = augmentations(phase.train)
    scene_of = phase.target_scene
    columns = target_values(phase)
    units = variant.units

    for kind in tasks.for_variant(variant.multimodal):
        task = tasks[kind]
        parts = context_parts(task, variant.context)
        count = 0
        for p in range(w.num_peds):
            members = phase.prompts.members[p, : phase.prompts.size[p]]
            traj = coords.traj[members]
            obs, pred = traj[:, :obs_len], traj[:, obs_len:]
            shown = [augment(obs, pred, a, aug, coords.flip_centre[scene_of[p]]) for a in range(aug.count)] if task.augmented else [(obs, pred)]
            for o, f in shown:
                texts = {
                    "caption": captions[scene_of[p]] if "caption" in parts else None,  # type: ignore[index]
                    "histories": prompts.traj_context([prompts.traj_text(x, units) for x in o], obs_len),
                }
                if task.coded:
                    answer = task.answer_text(int(labels[task.label][p]), pred_len=pred_len)  # type: ignore[index]
                else:
                    answer = task.answer_text(prompts.traj_text(f[0], units) if task.answer_kind == "trajectory" else prompts.point_text(f[0, -1], units), pred_len=pred_len)
                question, context = task.question_text(pred_len=pred_len), " ".join(texts[k] for k in parts)  # type: ignore[misc]
                values = {
                    "id": count,
                    "type": kind,
                    "obs": o[0].tolist(),
                    "pred": f[0].tolist(),
                    "prompt": prompts.question_prompt(question, context),
                    "answer": answer,
                }
                if chat is not None:
                    values["user"] = chat_form.user_text(question, context, chat.framing)
                    values["system"] = chat.system_prompt
                record = {}
                for field in fields:
                    if field.kind == TARGET:
                        record[field.key] = columns[field.source].value(p)
                    elif field.kind == TURNS:
                        record[field.key] = [{"role": role, "content": values[TURN_TEXT[role]]} for role in field.roles]
                    else:
                        record[field.key] = values[field.source]
                yield record
                count += 1


def reference_lines(
    phase: PhaseInput, variant: Variant, captions: Sequence[str] | None, labels: object | None = None, tasks: TaskRegistry = TASKS,
    chat: ChatForm | None = None,
) -> Iterator[str]:
    """The file's lines: ``json.dumps(round_floats(record)) + "\\n"``."""
    for record in reference_records(phase, variant, captions, labels, tasks, chat):
        yield json.dumps(round_floats(record)) + "\n"
