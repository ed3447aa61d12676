"""The dataset card (``DIR/README.md``) of an exported corpus, generated from its manifest.

The YAML header is the Hugging Face dataset-card format: one config per file, so
``datasets.load_dataset(DIR, "eth-train-8-12-meter-multimodal")`` picks a file (or use
``load_dataset("json", data_files=DIR/<file>)``).
"""

from __future__ import annotations

import json

from trajprep.tasks import TASKS


def _size(n: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


def _config_name(file: str) -> str:
    for suffix in (".gz", ".zst"):
        file = file.removesuffix(suffix)
    return file.removesuffix(".json").removesuffix(".parquet")


def dataset_card(manifest: dict) -> str:
    """Markdown with a YAML header listing every file of ``manifest``."""
    files: dict[str, dict] = manifest.get("files", {})
    task_types = tuple(manifest.get("options", {}).get("tasks", TASKS.names))
    lines = ["---", "license: cc-by-nc-4.0", "language:", "- en", "task_categories:", "- text-generation", "- time-series-forecasting"]
    lines += ["pretty_name: LMTraj trajectory question-answering corpus (trajprep)", "configs:"]
    for name, entry in files.items():
        data_files = [s["name"] for s in entry["shards"]] if "shards" in entry else [name]
        lines += [f"- config_name: {_config_name(name)}", "  data_files:"] + [f"  - {json.dumps(f)}" for f in data_files]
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
        "answer). Task types, in file order: " + ", ".join(f"`{t}`" for t in task_types) + ".",
        "",
        "- `meter` files: world coordinates in metres, 2 decimals in the text; `pixel` files: integer",
        "  pixels of the scene image at quarter resolution.",
        f"- `-multimodal` files hold all {len(task_types)} task types; the others forecasting only.",
        "- `-nocontext` files have no scene caption in the forecast prompts (the other task types keep it).",
        "- Train files: 200 augmented copies of every forecast record (shifts of -2..2 per axis, flip,",
        "  axis swap, time reversal) and a seeded shuffle of the neighbours in the prompts.",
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
