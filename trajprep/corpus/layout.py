"""The record layout of the corpus, described once: the fast assembler and the reference writer walk it.

A record is a JSON object whose keys come in :data:`RECORD_FIELDS` order. Each field says where its
value comes from:

- ``record``: the record's id (per task type, from 0; an augmented task counts its augmentations);
- ``constant``: the same for every record of a task type (``type``: the task's name);
- ``target``: one value per target, from :func:`target_values` (scene, frame, ...);
- ``trajectory``: the target's observed (``obs``) or future (``pred``) points as JSON arrays;
- ``text``: the prompt (question, context, ``answer:``) or the answer, as JSON strings;
- ``turns``: a chat record's list of turns ``{"role": ..., "content": ...}`` (:mod:`trajprep.corpus.chat`),
  whose contents are texts: the system prompt (a constant), the user text (the prompt in the form's
  framing) and the answer.

A chat record (:func:`record_fields` of a :class:`~trajprep.corpus.chat.ChatForm`) has the
:data:`METADATA_FIELDS` and then its turn lists instead of the two texts.

The prompt's context is :func:`context_parts`: the histories of the prompt set and the scene caption,
in the order the task puts them (``Task.caption_first``), joined by single spaces.

>>> [f.key for f in RECORD_FIELDS][:3]
['id', 'type', 'scene']
>>> from trajprep.corpus.chat import ChatForm
>>> [f.key for f in record_fields(ChatForm("prompt-completion"))][-3:]
['pred_traj', 'prompt', 'completion']
>>> from trajprep.tasks import TASKS
>>> context_parts(TASKS["forecast"], context=False), context_parts(TASKS["group"], context=False)
(('histories',), ('caption', 'histories'))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trajprep.corpus.chat import ChatForm
from trajprep.corpus.inputs import PhaseInput
from trajprep.tasks import Task

RECORD, CONSTANT, TARGET, TRAJECTORY, TEXT, TURNS = "record", "constant", "target", "trajectory", "text", "turns"


@dataclass(frozen=True)
class Field:
    key: str     # the JSON key
    kind: str    # record, constant, target, trajectory, text or turns
    source: str  # which value of its kind (the key for target fields)
    roles: tuple[str, ...] = ()  # turns: the roles of the list's turns, in order


# the text source of each chat role's content
TURN_TEXT: dict[str, str] = {"system": "system", "user": "user", "assistant": "answer"}

METADATA_FIELDS: tuple[Field, ...] = (
    Field("id", RECORD, "id"),
    Field("type", CONSTANT, "type"),
    Field("scene", TARGET, "scene"),
    Field("frame", TARGET, "frame"),            # the window's first frame id
    Field("n_ped", TARGET, "n_ped"),            # pedestrians in the window
    Field("ped_id", TARGET, "ped_id"),          # the target's index in its window
    Field("non_linear_ped", TARGET, "non_linear_ped"),
    Field("obs_traj", TRAJECTORY, "obs"),
    Field("pred_traj", TRAJECTORY, "pred"),
)

RECORD_FIELDS: tuple[Field, ...] = METADATA_FIELDS + (
    Field("observation", TEXT, "prompt"),
    Field("forecast", TEXT, "answer"),          # the paper's name for the answer, whatever the task
)

RECORD_KEYS: tuple[str, ...] = tuple(f.key for f in RECORD_FIELDS)


def record_fields(chat: ChatForm | None = None) -> tuple[Field, ...]:
    """The fields of a record: the paper's (:data:`RECORD_FIELDS`), or a chat form's."""
    if chat is None:
        return RECORD_FIELDS
    return METADATA_FIELDS + tuple(Field(key, TURNS, "chat", roles) for key, roles in chat.turns)


@dataclass(frozen=True)
class TargetValues:
    """The values of one per-target field: integers, or an index into a short table of values."""

    integers: np.ndarray | None = None   # (P,) int64
    table: tuple[object, ...] = ()       # distinct JSON values (str, bool)
    index: np.ndarray | None = None      # (P,) into ``table``

    def value(self, p: int) -> object:
        """The value of target ``p`` as the record holds it (a Python int, str or bool)."""
        return int(self.integers[p]) if self.integers is not None else self.table[int(self.index[p])]  # type: ignore[index]


def target_values(phase: PhaseInput) -> dict[str, TargetValues]:
    """Every ``target`` field's values for the targets of ``phase``."""
    w = phase.windows
    return {
        "scene": TargetValues(table=tuple(s.scene for s in phase.scenes), index=phase.target_scene),
        "frame": TargetValues(integers=np.repeat(w.frame, w.n_ped).astype(np.int64)),
        "n_ped": TargetValues(integers=np.repeat(w.n_ped, w.n_ped).astype(np.int64)),
        "ped_id": TargetValues(integers=np.asarray(w.ped_index, dtype=np.int64)),
        "non_linear_ped": TargetValues(table=(False, True), index=w.non_linear.astype(np.int64)),
    }


def context_parts(task: Task, context: bool) -> tuple[str, ...]:
    """The prompt context's parts in order: ``caption`` and ``histories``.

    The paper puts the caption first in every task but the forecast, which appends it after the
    histories, and only in the variants with context (``-nocontext`` files drop it there only).
    """
    if task.caption_first:
        return ("caption", "histories")
    return ("histories", "caption") if context else ("histories",)
