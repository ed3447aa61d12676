"""Every text template of the LMTraj corpus, and the number formatting of coordinates.

The strings are the paper's (``LMTrajectory/utils/preprocessor.py`` and ``utils/converter.py``), kept
here in one place so that the corpus writer, its fast byte assembler and the answer parser (the
inverse, in another module) cannot drift apart.

>>> import numpy as np
>>> traj_text(np.array([[1.0, -0.004], [10.315, 2.0]], dtype=np.float32), "meter")
'[(1.00, -0.00), (10.31, 2.00)]'
>>> history_sentence(1, "[(1, 2)]", 8)
'Pedestrian 1 moved along the trajectory [(1, 2)] for 8 frames.'
>>> question_prompt("forecast", "ctx", target=0, pred_len=12)
'question: What trajectory does pedestrian 0 follow for the next 12 frames? context: ctx answer:'
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

# Coordinate systems of the corpus ("meter" and "pixel" file variants).
UNITS: tuple[str, ...] = ("meter", "pixel")

# Number format of one coordinate: metres with 2 decimals (the float's exact binary value correctly
# rounded, as Python's ``format`` does), pixels as integers.
COORD_FORMAT: dict[str, str] = {"meter": "{:.2f}", "pixel": "{:d}"}

# Trajectory text: "[(x, y), (x, y), ...]".
TRAJ_PREFIX = "["
TRAJ_SUFFIX = "]"
TRAJ_SEPARATOR = ", "
COORD_PREFIX = "("
COORD_SUFFIX = ")"
COORD_SEPARATOR = ", "

# The observed history of one pedestrian of the prompt set (pedestrian 0 is the target).
HISTORY_TEMPLATE = "Pedestrian {i} moved along the trajectory {text} for {obs_len} frames."
QUESTION_ANSWER_TEMPLATE = "question: {question} context: {context} answer:"

# The task types in file order (a multimodal file holds all six, in this order).
TASK_TYPES: tuple[str, ...] = ("forecast", "destination", "direction", "group", "collision", "mimicry")

QUESTIONS: dict[str, str] = {
    "forecast": "What trajectory does pedestrian {target} follow for the next {pred_len} frames?",
    "destination": "At which coordinates does pedestrian {target} arrive after the next {pred_len} frames?",
    "direction": "In which direction will pedestrian {target} move in the future?",
    "group": "With which pedestrians does pedestrian {target} form a group?",
    "collision": "With which pedestrian does pedestrian {target} have a collision risk?",
    "mimicry": "Which pedestrian seems to walk similarly to pedestrian {target}?",
}

ANSWERS: dict[str, str] = {
    "forecast": "Pedestrian {target} will move along the trajectory {text} for the next {pred_len} frames.",
    "destination": "Pedestrian {target} will arrive at coordinate {coord} after the next {pred_len} frames.",
    "direction": "Pedestrian {target} will {direction}.",
    "group": "Pedestrian {target} forms a group with pedestrian {k}.",
    "collision": "Pedestrian {target} has a collision risk with pedestrian {k}.",
    "mimicry": "Pedestrian {target} walks similarly to pedestrian {k}.",
}

# Answers when a relation label is 0 (no such neighbour). The paper reuses "walk alone" for mimicry.
ANSWERS_NONE: dict[str, str] = {
    "group": "Pedestrian {target} will walk alone.",
    "collision": "Pedestrian {target} has no collision risk.",
    "mimicry": "Pedestrian {target} will walk alone.",
}

# Direction label codes (labels.Labels.direction) -> the answer's verb phrase.
DIRECTION_PHRASES: tuple[str, ...] = ("move forward", "move backward", "move left", "move right", "stop")

RELATION_TYPES: tuple[str, ...] = ("group", "collision", "mimicry")

TARGET = 0  # the target is always pedestrian 0 of its prompt set


def coord_text(value: float | int | np.generic, units: str) -> str:
    """One coordinate as the corpus writes it (``"{:.2f}"`` metres, ``"{:d}"`` pixels)."""
    return COORD_FORMAT[units].format(value)


def point_text(point: Iterable, units: str) -> str:
    """``(x, y)``."""
    return COORD_PREFIX + COORD_SEPARATOR.join(coord_text(v, units) for v in point) + COORD_SUFFIX


def traj_text(traj: np.ndarray, units: str) -> str:
    """A (T, 2) trajectory as ``[(x, y), ...]`` (float32/float64 metres or integer pixels)."""
    return TRAJ_PREFIX + TRAJ_SEPARATOR.join(point_text(p, units) for p in traj) + TRAJ_SUFFIX


def history_sentence(i: int, text: str, obs_len: int) -> str:
    return HISTORY_TEMPLATE.format(i=i, text=text, obs_len=obs_len)


def traj_context(obs_texts: Iterable[str], obs_len: int) -> str:
    """The histories of the prompt set, target first, joined by spaces."""
    return " ".join(history_sentence(i, t, obs_len) for i, t in enumerate(obs_texts))


def question(task: str, *, target: int = TARGET, pred_len: int) -> str:
    return QUESTIONS[task].format(target=target, pred_len=pred_len)


def question_prompt(task: str, context: str, *, target: int = TARGET, pred_len: int) -> str:
    """The ``observation`` field: question, context, and the ``answer:`` cue."""
    return QUESTION_ANSWER_TEMPLATE.format(question=question(task, target=target, pred_len=pred_len), context=context)


def forecast_answer(text: str, *, target: int = TARGET, pred_len: int) -> str:
    return ANSWERS["forecast"].format(target=target, text=text, pred_len=pred_len)


def destination_answer(coord: str, *, target: int = TARGET, pred_len: int) -> str:
    return ANSWERS["destination"].format(target=target, coord=coord, pred_len=pred_len)


def direction_answer(code: int, *, target: int = TARGET) -> str:
    return ANSWERS["direction"].format(target=target, direction=DIRECTION_PHRASES[int(code)])


def relation_answer(task: str, k: int, *, target: int = TARGET) -> str:
    """Group / collision / mimicry answer; ``k`` is the neighbour's prompt position (1..4), 0 = none."""
    if int(k) == 0:
        return ANSWERS_NONE[task].format(target=target)
    return ANSWERS[task].format(target=target, k=int(k))


def direction_answers(target: int = TARGET) -> list[str]:
    """The answer of each direction code, indexable by the code."""
    return [direction_answer(c, target=target) for c in range(len(DIRECTION_PHRASES))]


def relation_answers(task: str, max_k: int = 4, target: int = TARGET) -> list[str]:
    """The answer for each relation code 0..max_k, indexable by the code."""
    return [relation_answer(task, k, target=target) for k in range(max_k + 1)]
