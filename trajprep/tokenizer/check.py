"""Check a trainer config against the installed transformers *before* training.

The paper's trainer only meets some problems late: a tokenizer without ``sp_model`` at the first
evaluation (after a whole epoch), prompts longer than ``max_source_length`` silently truncated.
:func:`check_trainer_config` loads the tokenizer as the trainer does and tokenizes the fold's files
as it does, and says what to change.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from trajprep.errors import InputFormatError, MissingInputError, TrajprepError
from trajprep.corpus.trainer_config import TRAINER_DIR
from trajprep.tokenizer.hf import load_tokenizer


class TrainerConfigError(TrajprepError):
    """The trainer config names something that cannot work."""


@dataclass
class TrainerCheck:
    """What the trainer would see: files, tokenizer class, lengths and decoded answers."""

    config: Path
    train_file: Path
    val_file: Path
    tokenizer_class: str
    use_slow_tokenizer: bool
    records: int = 0
    longest_source: int = 0
    longest_target: int = 0
    truncated_sources: int = 0
    truncated_targets: int = 0
    decode_mismatches: int = 0
    problems: list[str] = field(default_factory=list)


def _records(path: Path, limit: int) -> list[dict]:
    """``limit`` records spread evenly over the file (a multimodal file is grouped by task type, so
    its first records would all be forecasts): the line starting after each of ``limit`` evenly
    spaced byte offsets; the whole file when it has fewer lines."""
    size = path.stat().st_size
    out: list[dict] = []
    with open(path, "rb") as f:
        starts = sorted({size * i // limit for i in range(limit)})
        last_end = -1
        for offset in starts:
            if offset <= last_end:
                continue
            f.seek(offset)
            if offset:
                f.readline()  # the rest of the line the offset fell into
            line = f.readline()
            last_end = f.tell() - 1
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise InputFormatError(path, None, line[:60], f"not a JSON record near byte {offset} ({exc.msg})") from None
    return out


def check_trainer_config(config_path: Path, fold: str, limit: int = 2000) -> TrainerCheck:
    """Load the config's tokenizer as the trainer does and run its preprocessing and decoding on
    ``limit`` records spread over each of the fold's train and val files."""
    config_path = Path(config_path)
    if not config_path.is_file():
        raise MissingInputError(config_path, "trainer config")
    try:
        cfg = json.loads(config_path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputFormatError(config_path, exc.lineno, exc.msg, "not JSON") from None
    for key in ("dataset_path", "metric", "tokenizer_name", "obs_len", "pred_len", "max_source_length", "max_target_length"):
        if key not in cfg:
            raise TrainerConfigError(f"{config_path}: no {key!r}")
    base = Path(cfg["dataset_path"]) / TRAINER_DIR
    stem = f"{fold}-%s-{cfg['obs_len']}-{cfg['pred_len']}-{cfg['metric']}"
    train_file, val_file = base / f"{stem % 'train'}-multimodal.json", base / f"{stem % 'val'}.json"
    for path in (train_file, val_file):
        if not path.is_file():
            raise MissingInputError(path, f"corpus file the trainer reads for fold {fold} (trajprep export --out {base})")
    slow = bool(cfg.get("use_slow_tokenizer", False))
    tokenizer = load_tokenizer(cfg["tokenizer_name"], use_slow_tokenizer=slow)
    report = TrainerCheck(config_path, train_file, val_file, type(tokenizer).__name__, slow)
    source_max, target_max = int(cfg["max_source_length"]), int(cfg["max_target_length"])
    val = _records(val_file, limit)
    for records in (_records(train_file, limit), val):
        sources = tokenizer([r["observation"] for r in records])["input_ids"]
        targets = tokenizer(text_target=[r["forecast"] for r in records])["input_ids"]
        report.records += len(records)
        report.longest_source = max([report.longest_source, *map(len, sources)])
        report.longest_target = max([report.longest_target, *map(len, targets)])
        report.truncated_sources += sum(len(s) > source_max for s in sources)
        report.truncated_targets += sum(len(t) > target_max for t in targets)
    targets = tokenizer(text_target=[r["forecast"] for r in val])["input_ids"]
    if slow:
        size = tokenizer.sp_model.get_piece_size()
        decoded = [tokenizer.sp_model.decode([t if t < size else 0 for t in row]) for row in targets]
    else:
        decoded = tokenizer.batch_decode(targets, skip_special_tokens=True)
    report.decode_mismatches = sum(d != r["forecast"] for d, r in zip(decoded, val))
    if report.truncated_sources:
        report.problems.append(f"{report.truncated_sources} prompts are longer than max_source_length {source_max} (longest {report.longest_source}): raise it")
    if report.truncated_targets:
        report.problems.append(f"{report.truncated_targets} answers are longer than max_target_length {target_max} (longest {report.longest_target}): raise it")
    if report.decode_mismatches:
        report.problems.append(f"{report.decode_mismatches} of {len(val)} val answers do not decode back to their text")
    return report
