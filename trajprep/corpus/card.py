"""The dataset card (``DIR/README.md``) of an exported corpus, generated from its manifest.

The YAML header is the Hugging Face dataset-card format, with the Hub's convention of one config per
subset and the phases as its splits: ``datasets.load_dataset(DIR, "eth-meter-multimodal")`` gives a
``DatasetDict`` with ``train`` / ``validation`` / ``test`` (the fold's phases train / val / test).
Every file is also a config of its own, named after the file, whose one split is named after its
phase (``load_dataset(DIR, "eth-test-8-12-meter-multimodal")["test"]``); ``load_dataset("json",
data_files=DIR/<file>)`` still reads a file alone, and the paper's trainer keeps reading the files
by name. A chat file (``export --format messages`` / ``prompt-completion``,
``<name>.messages.json``) is in configs of its own, its form appended to the name
(``eth-meter-multimodal-messages``, ``eth-test-8-12-meter-multimodal-messages``).
"""

from __future__ import annotations

import json

from trajprep.corpus.chat import CHAT_FORMATS
from trajprep.tasks import TASKS

# the Hugging Face split names of the corpus phases
SPLIT_OF_PHASE: dict[str, str] = {"train": "train", "val": "validation", "test": "test"}
DEFAULT_WINDOW = "8-12"


def _size(n: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


def _config_name(file: str) -> str:
    """The file's name without its storage extension; a chat form's ``.<form>`` becomes ``-<form>``
    (a config name of its own; the same length, so :func:`_kind` still cuts after it)."""
    for suffix in (".gz", ".zst"):
        file = file.removesuffix(suffix)
    file = file.removesuffix(".json").removesuffix(".parquet")
    for form in CHAT_FORMATS:
        if file.endswith("." + form):
            return file[: -len(form) - 1] + "-" + form
    return file


def _data_files(name: str, entry: dict) -> list[str]:
    return [s["name"] for s in entry["shards"]] if "shards" in entry else [name]


def _split(entry: dict) -> str:
    return SPLIT_OF_PHASE.get(entry["phase"], entry["phase"])


def subset_name(name: str, entry: dict) -> str:
    """The subset config a file belongs to: its name without the phase (and without the window
    lengths when they are the paper's 8-12): ``eth-test-8-12-meter-multimodal.json`` → ``eth-meter-multimodal``."""
    rest = _config_name(name).removeprefix(f"{entry['fold']}-{entry['phase']}-")
    return f"{entry['fold']}-{rest.removeprefix(DEFAULT_WINDOW + '-')}"


def _kind(name: str) -> str:
    """How a file is stored: ``json``, ``json-zst``, ``json-gz``, ``parquet``."""
    return name[len(_config_name(name)) + 1:].replace(".", "-")


def _unique(names: dict[tuple[str, str], object]) -> dict[tuple[str, str], str]:
    """(config name, storage kind) → the config's name, the kind appended where one directory holds
    the same subset or file in two kinds (e.g. ``.json`` and ``.json.zst`` from two exports)."""
    kinds: dict[str, int] = {}
    for base, _ in names:
        kinds[base] = kinds.get(base, 0) + 1
    return {(base, kind): base if kinds[base] == 1 else f"{base}-{kind}" for base, kind in names}


def subsets(files: dict[str, dict]) -> dict[str, dict[str, str]]:
    """Subset config → split → the file (manifest name) that holds it, splits in phase order."""
    grouped: dict[tuple[str, str], dict[str, str]] = {}
    for name, entry in files.items():
        grouped.setdefault((subset_name(name, entry), _kind(name)), {})[_split(entry)] = name
    order = list(SPLIT_OF_PHASE.values())
    named = _unique(grouped)
    return {named[key]: dict(sorted(splits.items(), key=lambda kv: (order.index(kv[0]) if kv[0] in order else len(order), kv[0])))
            for key, splits in grouped.items()}


def file_configs(files: dict[str, dict]) -> dict[str, str]:
    """Config name → file (manifest name), one per file."""
    named = _unique({(_config_name(name), _kind(name)): name for name in files})
    return {named[(_config_name(name), _kind(name))]: name for name in files}


def _yaml_data_files(splits: dict[str, list[str]]) -> list[str]:
    lines = ["  data_files:"]
    for split, paths in splits.items():
        lines += [f"  - split: {split}", "    path:"] + [f"    - {json.dumps(p)}" for p in paths]
    return lines


def _scenes(entry: dict) -> str:
    seen = dict.fromkeys(f"{p['scene']} ({p['subset']})" if p.get("subset") not in (None, "all") else p["scene"] for p in entry.get("parts", []))
    return ", ".join(seen) or "?"


def dataset_card(manifest: dict) -> str:
    """Markdown with a YAML header: one config per subset (phases as splits), then one per file."""
    files: dict[str, dict] = manifest.get("files", {})
    task_types = tuple(manifest.get("options", {}).get("tasks", TASKS.names))
    grouped = subsets(files)
    lines = ["---", "license: cc-by-nc-4.0", "language:", "- en", "task_categories:", "- text-generation", "- time-series-forecasting"]
    lines += ["pretty_name: LMTraj trajectory question-answering corpus (trajprep)", "configs:"]
    for subset, splits in grouped.items():
        lines += [f"- config_name: {subset}"] + _yaml_data_files({split: _data_files(name, files[name]) for split, name in splits.items()})
    for config, name in file_configs(files).items():
        lines += [f"- config_name: {config}"] + _yaml_data_files({_split(files[name]): _data_files(name, files[name])})
    lines += ["---", "", "# LMTraj trajectory question-answering corpus", ""]
    lines += [
        "Pedestrian-trajectory prediction posed as question answering, in the format of LMTraj",
        "(Bae et al., *Can Language Beat Numerical Regression? Language-Based Multimodal Trajectory",
        "Prediction*, CVPR 2024), written by `trajprep export` "
        f"(split `{manifest.get('split', '?')}`, corpus format {manifest.get('format_version', '?')}).",
        "",
        "## Records",
        "",
        ("Parquet, one row per record (trajectories as lists of [x, y]), columns in this order:"
         if manifest.get("options", {}).get("format") == "parquet" else "JSON Lines, one record per line, keys in this order:") + " `id` (per type, from 0), `type`, `scene`,",
        "`frame` (first frame of the 20-step window), `n_ped` (pedestrians in the window), `ped_id` (the",
        "target's index among them), `non_linear_ped`, `obs_traj` (8 points) and `pred_traj` (12 points) of",
        "the target as shown in the text, `observation` (question, context, `answer:`) and `forecast` (the",
        "answer)" + (" — the chat files have their turns instead of these two (below)" if any(e.get("format") in CHAT_FORMATS for e in files.values()) else "")
        + ". Task types, in file order: " + ", ".join(f"`{t}`" for t in task_types) + ".",
        "",
        "- `meter` files: world coordinates in metres, 2 decimals in the text; `pixel` files: integer",
        "  pixels of the scene image at quarter resolution.",
        f"- `-multimodal` files hold all {len(task_types)} task types; the others forecasting only.",
        "- `-nocontext` files have no scene caption in the forecast prompts (the other task types keep it).",
        "- Train files: 200 augmented copies of every forecast record (shifts of -2..2 per axis, flip,",
        "  axis swap, time reversal) and a seeded shuffle of the neighbours in the prompts.",
        "",
        "## Configurations and splits",
        "",
        "One configuration per subset, `<fold>-<variant>` (e.g. `eth-meter-multimodal`), with the fold's",
        "phases as splits: **`train` = phase train** (`<fold>-train-…`, what the paper trains on),",
        "**`validation` = phase val** (`<fold>-val-…`; the paper's trainer evaluates on the forecast-only",
        "one, `<fold>-val-8-12-<units>.json`, i.e. config `<fold>-<units>`) and **`test` = phase test**",
        "(`<fold>-test-…`, the fold's held-out scenes, on which the paper reports ADE/FDE).",
        "`datasets.load_dataset(DIR, \"eth-meter-multimodal\")` gives a `DatasetDict` with these splits.",
        "Each file is also a configuration of its own, named after the file (`eth-test-8-12-meter-multimodal`),",
        "with one split named after its phase; `load_dataset(\"json\", data_files=FILE)` (or `\"parquet\"`)",
        "reads a file alone, and the paper's trainer reads the files by name.",
        "",
    ]
    chat_files = {name: e for name, e in files.items() if e.get("format") in CHAT_FORMATS}
    if chat_files:
        lines += [
            "Chat configurations (`…-messages`, `…-prompt-completion`; `trajprep export --format messages`",
            "or `prompt-completion`) hold the same records for chat fine-tuning (TRL's `SFTTrainer` and",
            "tools that read its formats): the metadata keys above (`id` … `pred_traj`), then `messages`",
            "(`[system?, user, assistant]`) or `prompt` (`[system?, user]`) and `completion` (`[assistant]`),",
            "each turn `{\"role\", \"content\"}`. The assistant's content is the `forecast` text exactly; the",
            "user's is the question, a newline and the context (framing `plain`), or the `observation` text",
            "exactly (framing `t5`).",
            f"`datasets.load_dataset(DIR, \"{next(c for c, splits in grouped.items() if min(splits.values()) in chat_files)}\")` gives them by phase, as above.",
            "",
            "| chat file | form | framing | system prompt |",
            "|---|---|---|---|",
        ]
        for name, e in chat_files.items():
            system = e.get("system_prompt")
            shown = "none" if system is None else f"sha256 `{str(e.get('system_prompt_sha256'))[:16]}…` ({len(system)} characters)"
            lines.append(f"| `{name}` | {e['format']} | {e.get('framing', 'plain')} | {shown} |")
        lines.append("")
    lines += [
        "| configuration | split | phase | file | records | scenes |",
        "|---|---|---|---|---:|---|",
    ]
    for subset, splits in grouped.items():
        for split, name in splits.items():
            entry = files[name]
            lines.append(f"| `{subset}` | `{split}` | {entry['phase']} | `{name}` | {entry['total_records']:,} | {_scenes(entry)} |")
    lines += [
        "",
        "## Files",
        "",
        "| file | records | " + " | ".join(task_types) + " | size | sha256 |",
        "|---|---:|" + "---:|" * len(task_types) + "---:|---|",
    ]
    for name, e in files.items():
        per_type = [str(e.get("records", {}).get(t, "")) for t in task_types]
        shown = f"`{name}`" + (f" ({len(e['shards'])} shards)" if "shards" in e else "")
        digest = e["sha256"] or e["content_sha256"]  # a sharded file: of the whole content (None: --no-whole-digest)
        shown_digest = f"`{digest[:16]}…`" if digest else "per shard"
        lines.append(f"| {shown} | {e['total_records']:,} | " + " | ".join(per_type) + f" | {_size(e['bytes'])} | {shown_digest} |")
    versions = manifest.get("versions", {})
    lines += [
        "",
        "Full sha256 digests (of each shard, where a file is written in shards), options and input keys",
        "are in `manifest.json`. The shards of a file concatenate, in order, to the single file.",
        "",
        "## Provenance and terms",
        "",
        "Made from public research datasets (ETH/BIWI Walking Pedestrians, UCY Crowds-by-Example; other",
        "datasets where exported: Stanford Drone Dataset, Grand Central Station). None of it may be used",
        "commercially; see each dataset's terms. Scene captions: the paper's BLIP-2 captions unless",
        "regenerated with `trajprep caption`. Pseudo-labels (direction, group, collision, mimicry):",
        "profile `" + str(manifest.get("options", {}).get("profile", "lmtraj")) + "`.",
        "",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()) + ".",
        "",
    ]
    return "\n".join(lines)
