"""The chat form of a corpus record: the one place that maps the paper's texts to chat turns.

A record of ``export --format messages`` (or ``prompt-completion``) has the JSON corpus's metadata
keys, in their order and with their values (``id`` … ``pred_traj``), then its turns instead of
``observation`` / ``forecast``:

- ``messages``: ``"messages": [system?, user, assistant]``;
- ``prompt-completion``: ``"prompt": [system?, user], "completion": [assistant]``;

each turn ``{"role": ..., "content": ...}``. The assistant's content is the paper's ``forecast``
string exactly. The user's depends on the framing:

- ``plain`` (default): the task's question, a newline, the record's context (histories, caption).
  The T5 framing words ``question: ``, `` context: `` and `` answer:`` are dropped: a chat template
  already marks whose turn is what, a trailing ``answer:`` inside the user turn is noise to a chat
  model, and they cost tokens on every record;
- ``t5``: the paper's ``observation`` string exactly (byte for byte the JSON corpus's).

A system turn comes first only when a system prompt is given (``--system-prompt TEXT|FILE``).

>>> user_text("Where will pedestrian 0 go?", "Pedestrian 0 moved ...")
'Where will pedestrian 0 go?\\nPedestrian 0 moved ...'
>>> user_text("Where will pedestrian 0 go?", "Pedestrian 0 moved ...", "t5")
'question: Where will pedestrian 0 go? context: Pedestrian 0 moved ... answer:'
>>> ChatForm("prompt-completion", system_prompt="Be brief.").turns
(('prompt', ('system', 'user')), ('completion', ('assistant',)))
>>> chat_filename("eth-test-8-12-meter.json", "messages")
'eth-test-8-12-meter.messages.json'
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from trajprep import prompts
from trajprep.errors import TrajprepError

CHAT_FORMATS: tuple[str, ...] = ("messages", "prompt-completion")
FRAMINGS: tuple[str, ...] = ("plain", "t5")
DEFAULT_FRAMING = "plain"
# between the question and the context in the plain framing
PLAIN_SEPARATOR = "\n"
ROLES: tuple[str, ...] = ("system", "user", "assistant")
# --system-prompt values with no blank that end so (or name a folder) are meant as files
PROMPT_FILE_SUFFIXES: tuple[str, ...] = (".txt", ".md", ".prompt", ".jinja", ".json", ".yaml", ".yml")


class ChatFormError(TrajprepError):
    """An unknown chat format or framing, or an unusable system prompt."""


def user_frame(question: str, framing: str = DEFAULT_FRAMING) -> tuple[str, str]:
    """The user text around the context: ``head + context + tail`` is :func:`user_text`."""
    if framing == "plain":
        return question + PLAIN_SEPARATOR, ""
    if framing == "t5":
        head, tail = prompts.QUESTION_ANSWER_TEMPLATE.split("{context}")
        return head.format(question=question), tail.format()
    raise ChatFormError(f"unknown chat framing {framing!r}; choose from {', '.join(FRAMINGS)}")


def user_text(question: str, context: str, framing: str = DEFAULT_FRAMING) -> str:
    """The user turn's content of a record whose task asks ``question`` about ``context``."""
    head, tail = user_frame(question, framing)
    return head + context + tail


@dataclass(frozen=True)
class ChatForm:
    """How a file's records are turned into chat turns: format, framing, system prompt."""

    format: str
    framing: str = DEFAULT_FRAMING
    system_prompt: str | None = None

    def __post_init__(self) -> None:
        if self.format not in CHAT_FORMATS:
            raise ChatFormError(f"unknown chat format {self.format!r}; choose from {', '.join(CHAT_FORMATS)}")
        if self.framing not in FRAMINGS:
            raise ChatFormError(f"unknown chat framing {self.framing!r}; choose from {', '.join(FRAMINGS)}")
        if self.system_prompt is not None and not self.system_prompt.strip():
            raise ChatFormError("the system prompt is empty (leave --system-prompt out for none)")

    @property
    def roles(self) -> tuple[str, ...]:
        """The turns of a record in order."""
        return ROLES if self.system_prompt is not None else ROLES[1:]

    @property
    def turns(self) -> tuple[tuple[str, tuple[str, ...]], ...]:
        """(record key, roles of its turns) of each turn list, in record order."""
        if self.format == "messages":
            return (("messages", self.roles),)
        return (("prompt", self.roles[:-1]), ("completion", ("assistant",)))

    @property
    def system_sha256(self) -> str | None:
        return None if self.system_prompt is None else hashlib.sha256(self.system_prompt.encode("utf-8")).hexdigest()

    def describe(self) -> dict[str, object]:
        """What a manifest entry records of the form (a reader rebuilds it with :func:`chat_form_of`)."""
        return {"form": self.format, "framing": self.framing, "system_prompt": self.system_prompt, "system_prompt_sha256": self.system_sha256}


def chat_form_of(entry: dict) -> ChatForm | None:
    """The chat form a manifest entry (``manifest.json`` ``files[name]``) records; None for the paper's JSON."""
    if entry.get("format") not in CHAT_FORMATS:
        return None
    return ChatForm(entry["format"], entry.get("framing", DEFAULT_FRAMING), entry.get("system_prompt"))


def read_system_prompt(value: str) -> str:
    """``--system-prompt TEXT|FILE``: the content of an existing file (UTF-8, one trailing newline
    dropped: editors add it), else the text itself; a value without blanks that looks like a path
    (a ``/``, a suffix such as ``.txt``) and names no file is refused.

    >>> read_system_prompt("You forecast pedestrian trajectories.")
    'You forecast pedestrian trajectories.'
    >>> read_system_prompt("prompts/sytem.txt")
    Traceback (most recent call last):
    ...
    trajprep.corpus.chat.ChatFormError: prompts/sytem.txt: no such system prompt file (a prompt text needs a space; a file must exist)
    """
    path = Path(value)
    try:
        is_file = len(value) < 4096 and path.is_file()
    except OSError:  # a name too long for the filesystem, or unreadable parent: text
        is_file = False
    if not is_file:
        if not any(c.isspace() for c in value) and ("/" in value or path.suffix.lower() in PROMPT_FILE_SUFFIXES):
            # a mistyped file name would otherwise become the system prompt of every record, silently
            raise ChatFormError(f"{value}: no such system prompt file (a prompt text needs a space; a file must exist)")
        return value
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ChatFormError(f"{path}: the system prompt file is not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise ChatFormError(f"{path}: cannot read the system prompt file ({exc.strerror})") from None
    return text.removesuffix("\n").removesuffix("\r")


def turns(form: ChatForm, user: str, assistant: str) -> dict[str, list[dict[str, str]]]:
    """The record's turn lists (key -> turns) of one user and one assistant text (the slow path)."""
    content = {"system": form.system_prompt, "user": user, "assistant": assistant}
    return {key: [{"role": role, "content": content[role]} for role in roles] for key, roles in form.turns}  # type: ignore[misc]


def chat_filename(name: str, format: str) -> str:
    """A JSON corpus file's chat name: the form before the extension (``x.json`` -> ``x.messages.json``)."""
    if format not in CHAT_FORMATS:
        raise ChatFormError(f"unknown chat format {format!r}; choose from {', '.join(CHAT_FORMATS)}")
    stem, dot, suffix = name.partition(".json")
    if not dot:
        raise ChatFormError(f"{name}: not a .json file name")
    return f"{stem}.{format}{dot}{suffix}"


def _turn(record: dict, role: str) -> str:
    for key in ("messages", "prompt", "completion"):
        for turn in record.get(key) or ():
            if isinstance(turn, dict) and turn.get("role") == role:
                content = turn.get("content")
                if isinstance(content, str):
                    return content
    raise ChatFormError(f"record {record.get('type')} {record.get('id')}: no {role} turn")


def assistant_content(record: dict) -> str:
    """The answer of a record of any form: the assistant turn of a chat record, else ``forecast``."""
    if "forecast" in record:
        return record["forecast"]
    return _turn(record, "assistant")


def user_content(record: dict) -> str:
    """The prompt of a record of any form: the user turn of a chat record, else ``observation``."""
    if "observation" in record:
        return record["observation"]
    return _turn(record, "user")
