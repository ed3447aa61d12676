"""The paper's trainer configuration (``trainval.py --cfg FILE``), pointing at a trajprep corpus.

The LMTraj trainer reads ``<dataset_path>/preprocessed/<fold>-train-8-12-<metric>-multimodal.json``
and ``<fold>-val-8-12-<metric>.json`` (the fold comes from ``trainval.py --dataset``) and the
tokenizer directory ``tokenizer_name``. The keys and the training values below are those of the
paper's shipped ``config/config-<metric>.json``; trajprep sets the paths and ``use_slow_tokenizer``.

>>> cfg = trainer_config(Path("/data/datasets/preprocessed"), "meter", Path("/data/tokenizer"), True)
>>> cfg["dataset_path"], cfg["tokenizer_name"], cfg["use_slow_tokenizer"]
('/data/datasets', '/data/tokenizer', True)
"""

from __future__ import annotations

import importlib.metadata
import json
from pathlib import Path

TRAINER_DIR = "preprocessed"   # the trainer's fixed sub-directory of dataset_path
CONFIG_NAME = "lmtraj-config-{metric}.json"

# The paper's training settings (its config-meter.json / config-pixel.json), unchanged.
PAPER_SETTINGS: dict[str, object] = {
    "config_name": "config.json",
    "train": False,
    "eval": False,
    "model_name_or_path": "t5-small",
    "model_config_name": None,
    "model_type": None,
    "dataset_name": None,
    "obs_len": 8,
    "pred_len": 12,
    "preprocessing_num_workers": 64,
    "cache_dir": "./.cache/",
    "overwrite_cache": False,
    "pad_to_max_length": False,
    "history_column": "observation",
    "future_column": "forecast",
    "max_source_length": 512,
    "max_target_length": 128,
    "per_device_train_batch_size": 64,
    "per_device_eval_batch_size": 64,
    "per_device_inference_batch_size": 1024,
    "num_train_epochs": 8,
    "max_train_steps": None,
    "gradient_accumulation_steps": 1,
    "learning_rate": 0.0001,
    "weight_decay": 0.0,
    "lr_scheduler_type": "linear",
    "num_warmup_steps": 0,
    "seed": 0,
    "checkpoint_path": "./checkpoint/",
    "checkpoint_name": None,
    "checkpointing_steps": "epoch",
    "resume_from_checkpoint": None,
    "use_logger": False,
    "logger_type": "",
    "num_beams": 2,
    "deterministic": False,
    "top_k": 0,
    "temperature": 0.7,
    "best_of_n": 20,
    "num_samples": 1000,
}


def installed_transformers() -> str | None:
    """The installed transformers version, without importing it (~2 s)."""
    try:
        return importlib.metadata.version("transformers")
    except importlib.metadata.PackageNotFoundError:
        return None


def default_use_slow_tokenizer(version: str | None) -> bool:
    """The paper's setting (slow: sentencepiece decode) where transformers can give it: 4.x. 5.x has
    no sentencepiece-backed T5 tokenizer (see ``trajprep.tokenizer.hf.tokenizer_config``)."""
    return version is not None and int(version.split(".")[0]) < 5


def trainer_config(corpus_dir: Path, metric: str, tokenizer_dir: Path, use_slow_tokenizer: bool) -> dict[str, object]:
    """The paper's config with absolute paths to ``corpus_dir``'s parent and ``tokenizer_dir``."""
    cfg = dict(PAPER_SETTINGS)
    cfg.update(
        dataset_path=str(Path(corpus_dir).absolute().parent),
        metric=metric,
        tokenizer_name=str(Path(tokenizer_dir).absolute()),
        use_slow_tokenizer=use_slow_tokenizer,
    )
    order = ["config_name", "train", "eval", "model_name_or_path", "model_config_name", "model_type",
             "dataset_path", "dataset_name", "metric"]
    return {**{k: cfg[k] for k in order}, **{k: v for k, v in cfg.items() if k not in order}}


def config_text(cfg: dict[str, object]) -> str:
    return json.dumps(cfg, indent=4) + "\n"


def layout_problem(corpus_dir: Path) -> str | None:
    """Why the trainer would not find the corpus files, or None."""
    if Path(corpus_dir).absolute().name != TRAINER_DIR:
        return (f"the paper's trainer reads <dataset_path>/{TRAINER_DIR}/; {corpus_dir} is not named "
                f"'{TRAINER_DIR}', so export with --out .../{TRAINER_DIR} for the trainer config to point at it")
    return None
