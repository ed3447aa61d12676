"""What ``trajprep predict`` sends: the corpus file of a selection and each record's request.

A selection is a fold, a phase and a variant of an exported corpus directory; its file is found in
the directory's ``manifest.json`` (the entry's ``fold`` / ``phase`` / ``variant``), never guessed
from names. Where both the paper's JSON file and a chat form of the same selection are there, the
chat form wins for ``--format chat`` (it is what was trained) and the JSON file for ``--format t5``.

The request of a record is built the way the corpus trains a model:

- ``chat`` from a chat file (``messages`` or ``prompt-completion``): its turns without the
  assistant's, so the system prompt and the framing are the training ones (the manifest records
  them; a ``--system-prompt`` that differs is refused, since the model never saw it);
- ``chat`` from the paper's JSON file: the chat form built by :mod:`trajprep.corpus.chat` from the
  record's question and context (``--chat-framing``, ``--system-prompt``, default none), as
  ``export --format messages`` would have written it;
- ``t5``: the paper's T5 prompt (``question: ... context: ... answer:``), the record's
  ``observation`` exactly, sent as the ``prompt`` of a completions endpoint.

Only plain single files are read (not ``--shards``, ``--compress`` or parquet exports): a selection
whose file is one of those is an error saying so.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from trajprep import prompts
from trajprep.corpus import chat
from trajprep.corpus.export import read_manifest
from trajprep.errors import InputFormatError, TrajprepError
from trajprep.tasks import TASKS

FORMATS: tuple[str, ...] = ("chat", "t5")
# the T5 prompt's framing words around the question and the context
_T5_HEAD, _T5_MID, _T5_TAIL = "question: ", " context: ", " answer:"
assert prompts.QUESTION_ANSWER_TEMPLATE == _T5_HEAD + "{question}" + _T5_MID + "{context}" + _T5_TAIL


class PredictError(TrajprepError):
    """A predict input or output is not usable (the message names it and what to do)."""


@dataclass(frozen=True)
class Selection:
    """Which records: one fold, phase and variant of a corpus."""

    fold: str
    phase: str
    variant: str

    @property
    def name(self) -> str:
        """The predictions file's stem, e.g. ``eth-test-meter``."""
        return f"{self.fold}-{self.phase}-{self.variant}"


@dataclass(frozen=True)
class CorpusFile:
    """The corpus file of a selection and what its manifest entry says of it."""

    path: Path
    entry: dict
    form: chat.ChatForm | None       # None: the paper's JSON records

    @property
    def sha256(self) -> str:
        return str(self.entry.get("sha256"))


@dataclass(frozen=True)
class Item:
    """One record to answer: its ``(type, id)`` and the request body's prompt (chat turns or text)."""

    type: str
    id: int
    prompt: tuple[tuple[str, str], ...] | str    # ((role, content), ...) for chat, the text for t5

    @property
    def key(self) -> tuple[str, int]:
        return self.type, self.id

    def payload(self) -> list[dict[str, str]] | str:
        """What the client sends: the messages, or the prompt text."""
        if isinstance(self.prompt, str):
            return self.prompt
        return [{"role": role, "content": content} for role, content in self.prompt]


def find_corpus_file(corpus: Path, selection: Selection, format: str) -> CorpusFile:
    """The file of ``selection`` in the corpus directory ``corpus`` (by its manifest)."""
    corpus = Path(corpus)
    if not corpus.is_dir():
        raise PredictError(f"--corpus {corpus}: not a directory (an exported corpus: its manifest.json names the files)")
    files = read_manifest(corpus).get("files") or {}
    if not files:
        raise PredictError(f"--corpus {corpus}: no manifest.json of an export (run `trajprep export` into it first)")
    chosen = {
        name: e for name, e in files.items()
        if e.get("fold") == selection.fold and e.get("phase") == selection.phase and e.get("variant") == selection.variant
    }
    if not chosen:
        have = sorted({f"{e.get('fold')}/{e.get('phase')}/{e.get('variant')}" for e in files.values()})
        raise PredictError(
            f"--corpus {corpus}: no file of fold {selection.fold!r}, phase {selection.phase!r}, variant {selection.variant!r}; "
            f"it has {', '.join(have[:12])}{' ...' if len(have) > 12 else ''}"
        )
    # the trained form for chat requests, the paper's records for the T5 prompt
    def rank(item: tuple[str, dict]) -> tuple[int, str]:
        is_chat = item[1].get("format") in chat.CHAT_FORMATS
        return (0 if is_chat == (format == "chat") else 1, item[0])

    name, entry = min(chosen.items(), key=rank)
    if entry.get("format") not in (*chat.CHAT_FORMATS, "json") or entry.get("compress") or entry.get("shards"):
        raise PredictError(
            f"{corpus / name}: predict reads plain single JSON Lines files; this one is "
            f"{entry.get('format')}{', compressed ' + str(entry.get('compress')) if entry.get('compress') else ''}"
            f"{', in shards' if entry.get('shards') else ''}: export the selection again without --shards/--compress/--format parquet"
        )
    path = corpus / name
    if not path.is_file():
        raise PredictError(f"{path}: in the manifest but not on disk; run the export again")
    return CorpusFile(path, entry, chat.chat_form_of(entry))


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def split_t5(observation: str, path: Path, line: int) -> tuple[str, str]:
    """The question and the context of the paper's T5 prompt."""
    if not (observation.startswith(_T5_HEAD) and observation.endswith(_T5_TAIL) and _T5_MID in observation):
        raise InputFormatError(path, line, observation[:80], "not the paper's 'question: ... context: ... answer:' prompt")
    question, context = observation[len(_T5_HEAD): -len(_T5_TAIL)].split(_T5_MID, 1)
    return question, context


def split_plain(user: str, path: Path, line: int) -> tuple[str, str]:
    """The question and the context of a plain-framed user turn (question, newline, context)."""
    if chat.PLAIN_SEPARATOR not in user:
        raise InputFormatError(path, line, user[:80], "a plain-framed user turn needs the question, a newline and the context")
    question, context = user.split(chat.PLAIN_SEPARATOR, 1)
    return question, context


def record_prompt(
    record: dict, source: CorpusFile, format: str, form: chat.ChatForm | None, line: int,
) -> tuple[tuple[str, str], ...] | str:
    """The request prompt of one corpus record (see the module docstring)."""
    path = source.path
    if source.form is None:
        observation = record.get("observation")
        if not isinstance(observation, str):
            raise InputFormatError(path, line, sorted(record)[:8], "a corpus record needs its 'observation' text")
        if format == "t5":
            return observation
        question, context = split_t5(observation, path, line)
        assert form is not None
        user = chat.user_text(question, context, form.framing)
        system = form.system_prompt
    else:
        try:
            user = chat.user_content(record)
        except chat.ChatFormError as exc:
            raise InputFormatError(path, line, sorted(record)[:8], str(exc)) from None
        if format == "t5":
            if source.form.framing == "t5":
                return user
            question, context = split_plain(user, path, line)
            return prompts.QUESTION_ANSWER_TEMPLATE.format(question=question, context=context)
        system = source.form.system_prompt
    return ((("system", system),) if system is not None else ()) + (("user", user),)


def request_form(source: CorpusFile, format: str, framing: str | None, system_prompt: str | None) -> chat.ChatForm | None:
    """The chat form the requests take (None for t5): the corpus's own, or one built for its JSON records.

    A chat corpus fixes the form: a ``system_prompt`` or ``framing`` that differs from the manifest's
    is refused (the model was trained without it)."""
    if format not in FORMATS:
        raise PredictError(f"unknown --format {format!r}; choose from {', '.join(FORMATS)}")
    if format == "t5":
        if system_prompt is not None or framing is not None:
            raise PredictError("--system-prompt and --chat-framing apply to --format chat (the T5 prompt has neither)")
        return None
    if source.form is not None:
        trained = source.form
        if system_prompt is not None and system_prompt != trained.system_prompt:
            shown = "none" if trained.system_prompt is None else f"sha256 {trained.system_sha256[:16]}... ({len(trained.system_prompt)} characters)"
            raise PredictError(
                f"{source.path.name}: the corpus was exported with system prompt {shown}, not this --system-prompt; "
                "leave --system-prompt out to send the training one"
            )
        if framing is not None and framing != trained.framing:
            raise PredictError(f"{source.path.name}: the corpus was exported with framing {trained.framing!r}; leave --chat-framing out")
        return trained
    try:
        return chat.ChatForm("messages", framing or chat.DEFAULT_FRAMING, system_prompt)
    except chat.ChatFormError as exc:
        raise PredictError(str(exc)) from None


def read_items(
    source: CorpusFile, format: str, form: chat.ChatForm | None, limit: int | None = None,
) -> tuple[list[Item], dict[str, int], set[tuple[str, int]]]:
    """Every record's :class:`Item` in file order (the first ``limit`` of each type), how many
    records of each type the file holds, and all their ``(type, id)``."""
    items: list[Item] = []
    counts: dict[str, int] = {}
    seen: set[tuple[str, int]] = set()
    with open(source.path, encoding="utf-8") as handle:
        for line, text in enumerate(handle, 1):
            if not text.strip():
                continue
            try:
                record = json.loads(text)
            except json.JSONDecodeError as exc:
                raise InputFormatError(source.path, line, text[:80], f"not JSON ({exc.msg})") from None
            if not isinstance(record, dict):
                raise InputFormatError(source.path, line, text[:80], "not a JSON object")
            kind, rid = record.get("type"), record.get("id")
            if kind not in TASKS or isinstance(rid, bool) or not isinstance(rid, int):
                raise InputFormatError(source.path, line, (kind, rid), f"a record needs a task 'type' ({', '.join(TASKS.names)}) and an integer 'id'")
            if (kind, rid) in seen:
                raise InputFormatError(source.path, line, (kind, rid), "record (type, id) already on an earlier line")
            seen.add((kind, rid))
            counts[kind] = counts.get(kind, 0) + 1
            if limit is not None and counts[kind] > limit:
                continue
            items.append(Item(kind, rid, record_prompt(record, source, format, form, line)))
    if not items:
        raise PredictError(f"{source.path}: no records")
    return items, counts, seen
