"""Answer parser: the inverse of the corpus formatter, for scoring generated answers.

A forecast sentence becomes a ``(12, 2)`` float64 array; pixel answers (integers in a quarter-scale
image, the corpus's ``-pixel`` files) become metres through the scene's image→world homography with
the 0.25 scale undone. The five auxiliary answer types parse to a destination point, a direction
code (the index of its phrase in the task's ``choices``, as ``labels`` codes it), or a neighbour
index (``0`` = nobody: "will walk alone", "has no collision risk"). The templates come from the task
registry (:mod:`trajprep.tasks`) and the bracket characters from :mod:`trajprep.prompts`, the
formatter this module inverts; any task of a registry parses by its ``answer_kind``.

The paper (``utils/converter.py``, ``text2traj``) cuts the text from the first ``[(`` to the first
``)]``, deletes every character but digits, brackets, commas, dots and minus signs, and hands the rest
to Python's ``eval``: a code-execution hole, and arithmetic such as ``1-2`` silently becomes ``-1``.
This module scans the same span by hand instead, in linear time, on input of bounded length:

- a list of ``(x, y)`` pairs, numbers ``[+-]?digits[.digits]`` (or ``.digits``), blanks allowed around
  every token (the paper drops them too); anything else is an :class:`AnswerError` naming what and where;
- the paper's tolerance on the number of points: 11 points are padded by repeating the last one, 13 are
  cut to the first 12; any other count is an error (``strict=True`` accepts exactly 12).

>>> parse_forecast("Pedestrian 0 will move along the trajectory [(1.00, 2.50), (1.10, 2.40)] for the next 2 frames.", frames=2)
array([[1. , 2.5],
       [1.1, 2.4]])
>>> parse_direction("Pedestrian 0 will move left.")   # TASKS["direction"].choices[2]
2
>>> parse_neighbour("Pedestrian 0 forms a group with pedestrian 3.", "group")
3
>>> parse_neighbour("Pedestrian 0 will walk alone.", "group")
0

A record of any form (the paper's ``forecast``, a chat record's assistant turn) parses by its type:

>>> parse_record_answer({"type": "direction", "messages": [{"role": "user", "content": "..."},
...                      {"role": "assistant", "content": "Pedestrian 0 will move left."}]})
2
"""

from __future__ import annotations

import re
import string

import numpy as np

from trajprep import prompts
from trajprep.corpus.chat import assistant_content
from trajprep.errors import TrajprepError
from trajprep.tasks import CHOICE, MAX_NEIGHBOUR, NEIGHBOUR, POINT, TARGET, TASKS, TRAJECTORY, Task, TaskRegistry
from trajprep.geometry import apply_homography

PRED_LEN = 12
IMAGE_SCALE = 0.25            # pixel files are in a quarter-scale image (H' = H @ diag(1, 1, 0.25))
MAX_ANSWER_CHARS = 8192       # a 12-point answer is ~250 characters; longer text is rejected unread

ANSWER_TYPES: tuple[str, ...] = TASKS.names
NEIGHBOUR_TYPES: tuple[str, ...] = tuple(t.name for t in TASKS if t.answer_kind == NEIGHBOUR)

# The trajectory's punctuation, from the formatter: "[(x, y), (x, y)]". Separators are matched
# without their blanks (blanks are skipped everywhere), as the paper's cleanup drops them.
_OPEN_TRAJ = prompts.TRAJ_PREFIX + prompts.COORD_PREFIX
_OPEN_POINT = prompts.COORD_PREFIX
_CLOSE_POINT = prompts.COORD_SUFFIX
_CLOSE_TRAJ = prompts.TRAJ_SUFFIX
_COORD_SEP = prompts.COORD_SEPARATOR.strip()
_POINT_SEP = prompts.TRAJ_SEPARATOR.strip()

# All patterns below are free of nested or overlapping quantifiers, so every match is linear-time.
_BLANK = re.compile(r"[ \t\r\n]*")
_OPEN_TRAJ_RE = re.compile(re.escape(prompts.TRAJ_PREFIX) + r"[ \t\r\n]*" + re.escape(prompts.COORD_PREFIX))
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)")


def _template_regex(template: str, fields: dict[str, str]) -> re.Pattern[str]:
    """A template of :mod:`trajprep.prompts` as a regex: literal text escaped (any run of blanks where
    it has one, any case, final period optional), each ``{field}`` replaced by ``fields[field]``."""
    parts = []
    for literal, name, _, _ in string.Formatter().parse(template):
        literal = literal[:-1] if name is None and literal.endswith(".") else literal
        parts.append(r"[ \t]+".join(re.escape(w) for w in literal.split(" ")))
        if name is not None:
            parts.append(fields[name])
    return re.compile("".join(parts) + r"\.?", re.IGNORECASE)


_TARGET = str(TARGET)
_NEIGHBOUR = r"([0-9]{1,6})"


def _choice_regex(task: Task) -> re.Pattern[str]:
    phrases = "|".join(r"[ \t]+".join(map(re.escape, p.split())) for p in task.choices)
    return _template_regex(task.answer, {"target": _TARGET, "choice": "(" + phrases + ")"})


class AnswerError(TrajprepError):
    """A generated answer could not be parsed: what was wrong, where, and an excerpt of the text.

    >>> str(AnswerError("forecast", "no '[(' opening a trajectory", "I do not know.", 0))
    "forecast answer: no '[(' opening a trajectory at character 0: 'I do not know.'"
    """

    def __init__(self, kind: str, problem: str, text: str, position: int | None = None) -> None:
        self.kind = kind
        self.problem = problem
        self.position = position
        self.excerpt = _excerpt(text, position)
        where = "" if position is None else f" at character {position}"
        super().__init__(f"{kind} answer: {problem}{where}: {self.excerpt!r}")


def _excerpt(text: str, position: int | None, width: int = 40) -> str:
    if not isinstance(text, str):
        return repr(type(text).__name__)
    start = 0 if position is None else max(0, position - width // 2)
    piece = text[start : start + width]
    return ("…" if start else "") + piece + ("…" if start + width < len(text) else "")


def _check_text(kind: str, text: object) -> str:
    if not isinstance(text, str):
        raise AnswerError(kind, f"expected a string, got {type(text).__name__}", "", None)
    if len(text) > MAX_ANSWER_CHARS:
        raise AnswerError(kind, f"answer of {len(text)} characters exceeds the limit of {MAX_ANSWER_CHARS}", text, None)
    return text


def _skip_blank(text: str, pos: int) -> int:
    return _BLANK.match(text, pos).end()  # type: ignore[union-attr]  # matches the empty string too


def _expect(kind: str, text: str, pos: int, char: str, what: str) -> int:
    pos = _skip_blank(text, pos)
    if pos >= len(text):
        raise AnswerError(kind, f"text ends where {what} was expected", text, pos)
    if not text.startswith(char, pos):
        raise AnswerError(kind, f"expected {what}, found {text[pos]!r}", text, pos)
    return pos + len(char)


def _number(kind: str, text: str, pos: int, what: str) -> tuple[float, int]:
    pos = _skip_blank(text, pos)
    match = _NUMBER.match(text, pos)
    if match is None:
        found = repr(text[pos]) if pos < len(text) else "the end of the text"
        raise AnswerError(kind, f"expected {what} (a number), found {found}", text, pos)
    value = float(match.group())
    if not np.isfinite(value):
        raise AnswerError(kind, f"{what} is out of range", text, pos)
    return value, match.end()


def _point(kind: str, text: str, pos: int) -> tuple[float, float, int]:
    """Scan ``(x, y)`` starting at ``pos`` (blanks allowed); return x, y and the position after ``)``."""
    pos = _expect(kind, text, pos, _OPEN_POINT, f"{_OPEN_POINT!r} opening a point")
    x, pos = _number(kind, text, pos, "the x coordinate")
    pos = _expect(kind, text, pos, _COORD_SEP, f"{_COORD_SEP!r} between x and y")
    y, pos = _number(kind, text, pos, "the y coordinate")
    pos = _expect(kind, text, pos, _CLOSE_POINT, f"{_CLOSE_POINT!r} closing the point (a point has exactly 2 coordinates)")
    return x, y, pos


def parse_points(text: str, *, max_points: int = 4 * PRED_LEN, kind: str = "forecast") -> np.ndarray:
    """All points of the first ``[(x, y), ...]`` list in ``text``, as an ``(N, 2)`` float64 array.

    >>> parse_points("see [( 1, -2 ),(3.5,.5)] and [(9, 9)]")
    array([[ 1. , -2. ],
           [ 3.5,  0.5]])
    """
    text = _check_text(kind, text)
    opening = _OPEN_TRAJ_RE.search(text)
    if opening is None:
        raise AnswerError(kind, f"no {_OPEN_TRAJ!r} opening a trajectory", text, None)
    start = opening.start()
    pos = start + len(prompts.TRAJ_PREFIX)
    points: list[tuple[float, float]] = []
    while True:
        x, y, pos = _point(kind, text, pos)
        points.append((x, y))
        pos = _skip_blank(text, pos)
        if text.startswith(_CLOSE_TRAJ, pos):
            break
        if pos >= len(text):
            raise AnswerError(kind, f"text ends inside the trajectory (no closing {_CLOSE_TRAJ!r})", text, pos)
        if not text.startswith(_POINT_SEP, pos):
            raise AnswerError(kind, f"expected {_POINT_SEP!r} or {_CLOSE_TRAJ!r} after a point, found {text[pos]!r}", text, pos)
        if len(points) >= max_points:
            raise AnswerError(kind, f"more than {max_points} points", text, pos)
        pos += len(_POINT_SEP)
    return np.asarray(points, dtype=np.float64)


def fit_length(points: np.ndarray, frames: int = PRED_LEN, *, strict: bool = False, text: str = "") -> np.ndarray:
    """The paper's tolerance: ``frames - 1`` points repeat the last one, ``frames + 1`` drop the last.

    >>> fit_length(np.array([[0.0, 0.0], [1.0, 1.0]]), 3).tolist()
    [[0.0, 0.0], [1.0, 1.0], [1.0, 1.0]]
    """
    n = points.shape[0]
    if n == frames:
        return points
    if not strict and n == frames - 1 and n > 0:
        return np.concatenate([points, points[-1:]], axis=0)
    if not strict and n == frames + 1:
        return points[:frames]
    allowed = f"{frames}" if strict else f"{frames} ({frames - 1} and {frames + 1} are tolerated)"
    raise AnswerError("forecast", f"{n} points, expected {allowed}", text, None)


def to_metres(points: np.ndarray, homography: np.ndarray, image_scale: float = IMAGE_SCALE) -> np.ndarray:
    """Quarter-scale image pixels → metres: ``H' = H @ diag(1, 1, scale)``, then divide by w (any shape ``(..., 2)``).

    >>> to_metres(np.array([[1.0, 2.0]]), np.eye(3)).tolist()
    [[4.0, 8.0]]
    """
    points = np.asarray(points, dtype=np.float64)
    scaled = np.asarray(homography, dtype=np.float64) @ np.diag([1.0, 1.0, image_scale])
    return apply_homography(scaled, points.reshape(-1, 2)).reshape(points.shape)


def parse_forecast(
    text: str,
    frames: int = PRED_LEN,
    *,
    homography: np.ndarray | None = None,
    image_scale: float = IMAGE_SCALE,
    strict: bool = False,
) -> np.ndarray:
    """A forecast sentence → ``(frames, 2)`` float64; with ``homography`` (pixel answers) in metres.

    Raises :class:`AnswerError` for anything but a list of ``frames`` points (± 1 unless ``strict``).
    """
    points = fit_length(parse_points(text, max_points=max(frames + 2, 2)), frames, strict=strict, text=text)
    return points if homography is None else to_metres(points, homography, image_scale)


def parse_destination(
    text: str, *, homography: np.ndarray | None = None, image_scale: float = IMAGE_SCALE, kind: str = "destination"
) -> np.ndarray:
    """``... arrive at coordinate (X, Y) ...`` → ``(2,)`` float64 (metres with ``homography``).

    >>> parse_destination("Pedestrian 0 will arrive at coordinate (4.87, -7.16) after the next 12 frames.").tolist()
    [4.87, -7.16]
    """
    text = _check_text(kind, text)
    start = text.find(_OPEN_POINT)
    if start < 0:
        raise AnswerError(kind, f"no {_OPEN_POINT!r} opening a coordinate", text, None)
    x, y, _ = _point(kind, text, start)
    point = np.array([[x, y]], dtype=np.float64)
    return (point if homography is None else to_metres(point, homography, image_scale))[0]


def parse_choice(text: str, task: Task) -> int:
    """The code of a choice answer (a direction, ...): the index of its phrase in ``task.choices``."""
    if task.answer_kind != CHOICE:
        raise AnswerError(task.name, "not a choice answer type", "", None)
    text = _check_text(task.name, text)
    phrases = [" ".join(p.lower().split()) for p in task.choices]
    codes = {phrases.index(" ".join(m.group(1).lower().split())) for m in _choice_regex(task).finditer(text)}
    if not codes:
        example = task.answer_text(0, pred_len=PRED_LEN)
        raise AnswerError(task.name, f"no {task.name} answer like {example!r} ({', '.join(task.choices)})", text, None)
    if len(codes) > 1:
        found = ", ".join(task.choices[c] for c in sorted(codes))
        raise AnswerError(task.name, f"several {task.name}s ({found})", text, None)
    return codes.pop()


def parse_direction(text: str) -> int:
    """The direction code of a direction answer: the index of its phrase in ``TASKS["direction"].choices``."""
    return parse_choice(text, TASKS["direction"])


def parse_neighbour(text: str, kind: str, tasks: TaskRegistry = TASKS) -> int:
    """The neighbour ``k`` (1..4) named by a group/collision/mimicry answer, or 0 for "nobody"."""
    neighbour_types = [t.name for t in tasks if t.answer_kind == NEIGHBOUR]
    if kind not in neighbour_types:
        raise AnswerError(kind, f"not a neighbour answer type (one of {', '.join(neighbour_types)})", "", None)
    task = tasks[kind]
    text = _check_text(kind, text)
    named = {int(m.group(1)) for m in _template_regex(task.answer, {"target": _TARGET, "k": _NEIGHBOUR}).finditer(text)}
    nobody = _template_regex(task.answer_none, {"target": _TARGET}).search(text) is not None
    if named and nobody:
        raise AnswerError(kind, "names a pedestrian and says nobody", text, None)
    if nobody:
        return 0
    if not named:
        examples = " or ".join(repr(task.answer_text(k, pred_len=PRED_LEN)) for k in (1, 0))
        raise AnswerError(kind, f"no {kind} answer like {examples}", text, None)
    if len(named) > 1:
        raise AnswerError(kind, f"names several pedestrians ({', '.join(map(str, sorted(named)))})", text, None)
    k = named.pop()
    if not 1 <= k <= MAX_NEIGHBOUR:
        raise AnswerError(kind, f"pedestrian {k} is not a neighbour (1..{MAX_NEIGHBOUR})", text, None)
    return k


def parse_answer(
    kind: str, text: str, *, homography: np.ndarray | None = None, frames: int = PRED_LEN, tasks: TaskRegistry = TASKS
) -> np.ndarray | int:
    """Parse an answer of any task type of ``tasks`` (by default :data:`ANSWER_TYPES`), by its answer kind."""
    if kind not in tasks:
        raise AnswerError(str(kind), f"unknown answer type (one of {', '.join(tasks.names)})", "", None)
    task = tasks[kind]
    if task.answer_kind == TRAJECTORY:
        return parse_forecast(text, frames, homography=homography)
    if task.answer_kind == POINT:
        return parse_destination(text, homography=homography, kind=kind)
    if task.answer_kind == CHOICE:
        return parse_choice(text, task)
    return parse_neighbour(text, kind, tasks)


def parse_record_answer(
    record: dict, *, homography: np.ndarray | None = None, frames: int = PRED_LEN, tasks: TaskRegistry = TASKS
) -> np.ndarray | int:
    """Parse a corpus record's answer by its ``type``: the ``forecast`` of the paper's records, the
    assistant turn of a chat record (``messages`` or ``prompt-completion``, :mod:`trajprep.corpus.chat`)."""
    return parse_answer(str(record.get("type")), assistant_content(record), homography=homography, frames=frames, tasks=tasks)
