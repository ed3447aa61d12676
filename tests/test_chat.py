"""``trajprep export --format messages|prompt-completion``: the chat records hold the paper's own texts.

The oracle is the paper's files: every golden record, rewritten here by hand into the chat record
of chatspec (metadata keys in order, then the turns), must be the exported line byte for byte —
for the eth test files (all 8 variants, both forms, both framings, with and without a system prompt)
and the three train-mini files (200 augmentations, worker processes, shards, zstd and gzip). Other
folds, phases, the trajnet split, --shard-size, --min-peds and the compressions are checked against
their JSON twins exported with the same options. The fast assembler equals the reference writer on
random phases, the stream and the card's configs give the same records, and the answer parser
reads every golden record's assistant turn back. (The datasets over the stream: test_iterable.py;
the stream in shards and sampled: test_stream.py; --engine dask: test_cluster.py.)
"""

from __future__ import annotations

import gzip
import hashlib
import json
import re
import zstandard
from pathlib import Path

import pytest

from labels import compute_labels
from trajprep.corpus.assemble import ChunkAssembler, file_context
from trajprep.corpus.chat import ChatForm, ChatFormError, chat_form_of, read_system_prompt, user_content
from trajprep.corpus.reference import reference_lines
from trajprep.corpus.stream import CorpusStream
from trajprep.corpus.variants import VARIANTS, Variant
from trajprep.eval.answers import parse_answer, parse_record_answer
from trajprep.splits import SplitPart
from trajprep.store import TrackStore

from test_export import CAPTIONS, random_phase

# chatspec: the JSON corpus's metadata keys, in this order, before the turns
METADATA = ("id", "type", "scene", "frame", "n_ped", "ped_id", "non_linear_ped", "obs_traj", "pred_traj")
SYSTEM = 'You forecast pedestrian trajectories. Answer in the corpus\'s "[(x, y), ...]" form — ünï.'


def user_of(observation: str, framing: str) -> str:
    """chatspec's user text of the paper's T5 prompt ``question: Q context: C answer:``."""
    assert observation.startswith("question: ") and observation.endswith(" answer:")
    question, sep, context = observation[len("question: "): -len(" answer:")].partition(" context: ")
    assert sep
    return observation if framing == "t5" else question + "\n" + context


def chat_line(golden_line: bytes, form: str, framing: str, system: str | None) -> bytes:
    """The chat record of one of the paper's lines, written out by hand from chatspec."""
    r = json.loads(golden_line)
    user = user_of(r["observation"], framing)
    asked = ([{"role": "system", "content": system}] if system is not None else []) + [{"role": "user", "content": user}]
    answer = [{"role": "assistant", "content": r["forecast"]}]
    record = {k: r[k] for k in METADATA}
    if form == "messages":
        record["messages"] = asked + answer
    else:
        record["prompt"], record["completion"] = asked, answer
    return (json.dumps(record) + "\n").encode()


def chat_file(golden: bytes, form: str, framing: str, system: str | None) -> bytes:
    return b"".join(chat_line(line, form, framing, system) for line in golden.splitlines(keepends=True))


def assembled(phase, variant: Variant, labels, chat: ChatForm, chunk: int) -> bytes:
    ctx = file_context(phase, variant, CAPTIONS, labels, chat=chat)
    asm = ChunkAssembler()
    return b"".join(asm.chunk(ctx, k, s, min(s + chunk, ctx.num_targets)).tobytes() for k in ctx.task_names for s in range(0, ctx.num_targets, chunk))


FORMS = [
    ChatForm("messages"),
    ChatForm("messages", "t5", SYSTEM),
    ChatForm("prompt-completion", "plain", "Be brief.\n\tReally."),
    ChatForm("prompt-completion", "t5"),
]


# --------------------------------------------------------------------------- fast path = reference


@pytest.mark.parametrize("form", FORMS, ids=lambda f: f"{f.format}-{f.framing}-{'system' if f.system_prompt else 'none'}")
def test_assembled_chat_lines_equal_the_reference_writer(form: ChatForm) -> None:
    """Every variant of a random val/test phase (escapes in captions and scene names, lone pedestrians)."""
    phase = random_phase(2, train=False)
    labels = compute_labels(phase.windows, phase.prompts, "lmtraj")
    for variant in VARIANTS:
        expected = "".join(reference_lines(phase, variant, CAPTIONS, labels, chat=form)).encode()
        assert assembled(phase, variant, labels, form, chunk=5) == expected, variant.name


def test_assembled_train_chat_lines_equal_the_reference_writer() -> None:
    """A random train phase (200 augmentations per forecast target), both forms."""
    phase = random_phase(7, train=True, min_peds=2)
    w = phase.windows
    keep = int(w.offsets[3])
    from trajprep.corpus.inputs import PhaseInput
    from trajprep.windows import prompt_sets

    small = type(w)(w.scene[:3], w.frame[:3], w.offsets[:4], w.agent_id[:keep], w.traj[:keep], w.non_linear[:keep], w.obs_len)
    phase = PhaseInput(small, prompt_sets(small, shuffle_seed=0), phase.window_scene[:3], phase.scenes, True)
    labels = compute_labels(phase.windows, phase.prompts, "lmtraj")
    for form, variant in ((FORMS[1], "meter-multimodal"), (FORMS[2], "pixel-nocontext")):
        v = Variant.parse(variant)
        assert assembled(phase, v, labels, form, chunk=2) == "".join(reference_lines(phase, v, CAPTIONS, labels, chat=form)).encode()


# --------------------------------------------------------------------------- the paper's files


def export(cli, store: Path, out: Path, *extra: object, check: bool = True):
    return cli("export", "--store", store, "--out", out, "--folds", "eth", "--phases", "test", "--quiet", *extra, check=check)


@pytest.fixture(scope="module")
def chat_exports(tmp_path_factory: pytest.TempPathFactory, eth_ucy_store: Path, cli) -> dict[str, Path]:
    """eth test through the command line: messages (plain, no system prompt) into a folder that
    already holds two of the paper's files, prompt-completion (t5, a system prompt from a file)."""
    root = tmp_path_factory.mktemp("chat")
    export(cli, eth_ucy_store, root / "messages", "--variants", "meter-multimodal,pixel")
    export(cli, eth_ucy_store, root / "messages", "--format", "messages")
    (root / "system.txt").write_text(SYSTEM + "\n", encoding="utf-8")
    export(cli, eth_ucy_store, root / "pc", "--format", "prompt-completion", "--chat-framing", "t5", "--system-prompt", root / "system.txt", "--jobs", "2")
    return {"messages": root / "messages", "prompt-completion": root / "pc"}


CASES = {"messages": ("plain", None), "prompt-completion": ("t5", SYSTEM)}


@pytest.mark.parametrize("form", list(CASES))
def test_chat_files_hold_the_papers_records(chat_exports: dict[str, Path], shared_root: Path, form: str) -> None:
    """All 8 eth test variants: each line is the paper's record rewritten by chatspec, byte for byte;
    the manifest records the form, framing and system prompt; the paper's files beside them are untouched."""
    framing, system = CASES[form]
    out = chat_exports[form]
    manifest = json.loads((out / "manifest.json").read_text())
    for variant in VARIANTS:
        golden = (shared_root / "golden/eth-test" / f"eth-test-8-12-{variant.name}.json").read_bytes()
        name = f"eth-test-8-12-{variant.name}.{form}.json"
        assert (out / name).read_bytes() == chat_file(golden, form, framing, system), name
        entry = manifest["files"][name]
        assert (entry["format"], entry["framing"], entry["system_prompt"]) == (form, framing, system)
        assert chat_form_of(entry) == ChatForm(form, framing, system)
    if form == "messages":  # exported earlier into the same folder: still the paper's bytes, still in the manifest
        for variant in ("meter-multimodal", "pixel"):
            name = f"eth-test-8-12-{variant}.json"
            assert (out / name).read_bytes() == (shared_root / "golden/eth-test" / name).read_bytes()
            assert manifest["files"][name]["format"] == "json" and "framing" not in manifest["files"][name]
    assert not list(out.glob("lmtraj-config-*.json")) or form == "messages"  # chat exports write no trainer config
    assert sorted(p.name for p in chat_exports["prompt-completion"].glob("lmtraj-config-*")) == []


TRAIN_MINI = ("meter-multimodal", "meter-nocontext", "pixel-multimodal")  # the golden train-mini files


def train_mini_golden(shared_root: Path, variant: str) -> bytes:
    return gzip.decompress((shared_root / "golden/train-mini" / f"hotel-train-8-12-{variant}.json.gz").read_bytes())


@pytest.fixture(scope="module")
def train_mini_chat(train_mini_store: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """golden/train-mini's phase (200 augmented forecast records per target, seeded neighbour shuffle)
    in messages form, its three golden variants: 2 worker processes, 3 zstd shards, a system prompt."""
    from trajprep.corpus.export import ExportOptions, PhaseSpec, export_corpus

    out = tmp_path_factory.mktemp("train-mini-chat")
    spec = PhaseSpec("hotel", "train", (SplitPart("eth-ucy", "biwi_hotel", "train"),))
    variants = tuple(Variant.parse(v) for v in TRAIN_MINI)
    options = ExportOptions(variants=variants, jobs=2, shards=3, compress="zstd", format="messages", system_prompt="Hi.")
    export_corpus(TrackStore.open(train_mini_store), out, [spec], options)
    return out


def test_train_phase_chat_files_in_shards_with_workers(train_mini_chat: Path, shared_root: Path) -> None:
    """The three train-mini files, decompressed and their shards joined: the paper's records in chat form;
    the manifest lists the shards and the chat form."""
    manifest = json.loads((train_mini_chat / "manifest.json").read_text())["files"]
    for variant in TRAIN_MINI:
        names = [f"hotel-train-8-12-{variant}-{i:05d}-of-00003.messages.json.zst" for i in range(3)]
        data = b"".join(zstandard.ZstdDecompressor().stream_reader((train_mini_chat / n).read_bytes(), read_across_frames=True).read() for n in names)
        assert data == chat_file(train_mini_golden(shared_root, variant), "messages", "plain", "Hi."), variant
        entry = manifest[f"hotel-train-8-12-{variant}.messages.json.zst"]
        assert [s["name"] for s in entry["shards"]] == names and entry["system_prompt"] == "Hi." and entry["framing"] == "plain"
    assert manifest["hotel-train-8-12-meter-multimodal.messages.json.zst"]["total_records"] == 9225


def test_train_phase_prompt_completion_gzip_in_one_process(train_mini_store: Path, shared_root: Path, tmp_path: Path) -> None:
    """The other form on the other path: prompt-completion, t5 framing, gzip, no workers, one file."""
    from trajprep.corpus.export import ExportOptions, PhaseSpec, export_corpus

    spec = PhaseSpec("hotel", "train", (SplitPart("eth-ucy", "biwi_hotel", "train"),))
    options = ExportOptions(variants=(Variant.parse("pixel-multimodal"),), compress="gzip", format="prompt-completion", chat_framing="t5")
    export_corpus(TrackStore.open(train_mini_store), tmp_path, [spec], options)
    data = gzip.decompress((tmp_path / "hotel-train-8-12-pixel-multimodal.prompt-completion.json.gz").read_bytes())
    assert data == chat_file(train_mini_golden(shared_root, "pixel-multimodal"), "prompt-completion", "t5", None)


def test_answer_parser_reads_every_train_mini_assistant_turn_back(train_mini_chat: Path, shared_root: Path) -> None:
    """Every golden train-mini record (27,450: the 200 augmentations of each forecast and the five
    other types): the parsed assistant text of the exported chat record is the parsed forecast. (~20 s
    under load: the parser's own speed, ~0.4 ms a forecast.)"""
    seen = set()
    for variant in TRAIN_MINI:
        entry = json.loads((train_mini_chat / "manifest.json").read_text())["files"][f"hotel-train-8-12-{variant}.messages.json.zst"]
        data = b"".join(zstandard.ZstdDecompressor().stream_reader((train_mini_chat / s["name"]).read_bytes(), read_across_frames=True).read() for s in entry["shards"])
        for line, paper in zip(data.splitlines(), train_mini_golden(shared_root, variant).splitlines(), strict=True):
            record, truth = json.loads(line), json.loads(paper)
            got, want = parse_record_answer(record), parse_answer(truth["type"], truth["forecast"])
            assert (got == want).all() if hasattr(got, "shape") else got == want, (variant, truth["type"], truth["id"])
            seen.add(record["type"])
    assert seen == {"forecast", "destination", "direction", "group", "collision", "mimicry"}


# --------------------------------------------------------------------------- every JSON path, in chat form


def content_of(out: Path, name: str, entry: dict) -> bytes:
    """A corpus file's content: its shards (or itself) in order, decompressed."""
    pieces = [s["name"] for s in entry["shards"]] if "shards" in entry else [name]
    data = b""
    for piece in pieces:
        raw = (out / piece).read_bytes()
        if piece.endswith(".zst"):
            raw = zstandard.ZstdDecompressor().stream_reader(raw, read_across_frames=True).read()
        elif piece.endswith(".gz"):
            raw = gzip.decompress(raw)
        data += raw
    return data


MATRIX = {
    # split, its options, chat form
    "val-gzip-shard-size": (["--folds", "univ", "--phases", "val", "--variants", "meter-nocontext,pixel", "--compress", "gzip", "--shard-size", "400KB"],
                            ChatForm("messages", "t5", SYSTEM)),
    "test-zstd-shards-jobs": (["--folds", "hotel", "--phases", "test", "--variants", "meter,pixel-multimodal", "--min-peds", "3", "--compress", "zstd", "--shards", "2", "--jobs", "2"],
                              ChatForm("prompt-completion")),
    "trajnet": (["--split", "trajnet", "--phases", "test", "--variants", "meter-nocontext,pixel-nocontext"], ChatForm("messages", system_prompt="Forecast.")),
}


def chat_args(form: ChatForm) -> list[str]:
    return ["--format", form.format, "--chat-framing", form.framing, *(["--system-prompt", form.system_prompt] if form.system_prompt else [])]


@pytest.mark.parametrize("case", list(MATRIX))
def test_every_json_path_writes_the_same_records_in_chat_form(case: str, cli, eth_ucy_store: Path, store_of, data_root: Path, tmp_path: Path) -> None:
    """Other folds, phases, splits (trajnet: lone pedestrians, SDD's pixels), variants, gzip and zstd,
    --shards, --shard-size, --min-peds, worker processes, through the command line: each chat file's
    content is its JSON twin's (the same options), line by line in chat form; the manifests agree on
    records, targets and parts; the card names the chat configs; a re-run skips, a new system prompt rewrites."""
    args, form = MATRIX[case]
    if case == "trajnet":
        if not (data_root / "sdd/trajnet-ynet-pixel").is_dir():
            pytest.skip("no TrajNet SDD split in the data root")
        store = store_of("sdd-trajnet")
    else:
        store = eth_ucy_store
    common = ["--store", store, "--quiet", "--no-trainer-config", *args]
    cli("export", "--out", tmp_path / "json", *common)
    cli("export", "--out", tmp_path / "chat", *common, *chat_args(form))
    paper = json.loads((tmp_path / "json" / "manifest.json").read_text())["files"]
    chat = json.loads((tmp_path / "chat" / "manifest.json").read_text())["files"]
    assert len(chat) == len(paper) == 2
    card = (tmp_path / "chat" / "README.md").read_text()
    for name, entry in paper.items():
        chat_name = name.replace(".json", f".{form.format}.json")
        twin = chat[chat_name]
        assert content_of(tmp_path / "chat", chat_name, twin) == chat_file(content_of(tmp_path / "json", name, entry), form.format, form.framing, form.system_prompt), chat_name
        for key in ("fold", "phase", "variant", "targets", "records", "total_records", "parts", "compress", "augmentations"):
            assert twin[key] == entry[key], key
        # (--shard-size: as many shards as the bytes need, so the counts may differ; --shards N: N each)
        assert ("shards" in twin) == ("shards" in entry) and ("--shards" not in args or len(twin["shards"]) == len(entry["shards"]))
        assert chat_form_of(twin) == form and f"config_name: {name.split('.')[0]}-{form.format}" in card
    rerun = cli("export", "--out", tmp_path / "chat", *common, *chat_args(form))
    assert "0 written, 2 skipped" in rerun.stdout
    if case == "val-gzip-shard-size":
        other = cli("export", "--out", tmp_path / "chat", *common, *chat_args(ChatForm(form.format, form.framing, "Another prompt.")))
        assert "2 written, 0 skipped" in other.stdout
        entry = json.loads((tmp_path / "chat" / "manifest.json").read_text())["files"]
        assert {e["system_prompt"] for e in entry.values()} == {"Another prompt."}


# --------------------------------------------------------------------------- readers of the records


def test_stream_yields_the_command_lines_files(chat_exports: dict[str, Path], eth_ucy_store: Path) -> None:
    """CorpusStream (whole, in shards, as Arrow tables) with the chat form the command line wrote the
    file in (t5 framing and a system prompt read from a file included). The datasets over the stream:
    tests/test_iterable.py."""
    store = TrackStore.open(eth_ucy_store)
    for form, (framing, system) in CASES.items():
        chat = ChatForm(form, framing, system)
        stream = CorpusStream(store, "leave-one-out", "eth", "test", Variant.parse("meter-multimodal"), chat=chat, chunk_bytes=64 << 10)
        data = (chat_exports[form] / stream.filename).read_bytes()
        assert b"".join(stream.chunks()) == data
        assert b"".join(b"".join(stream.lines((i, 3))) for i in range(3)) == data
        records = [json.loads(line) for line in data.splitlines()]
        tables = list(stream.tables())
        assert tables[0].column_names == [*METADATA, *(["messages"] if form == "messages" else ["prompt", "completion"])]
        assert [row for t in tables for row in t.to_pylist()] == records


def test_load_dataset_reads_every_chat_config(chat_exports: dict[str, Path], tmp_path: Path) -> None:
    """The card's configs: a subset (phases as splits) and a file's own, for both forms; the paper's
    configs beside them still load the paper's records."""
    datasets = pytest.importorskip("datasets")
    out = chat_exports["messages"]
    card = (out / "README.md").read_text()
    assert "config_name: eth-meter-multimodal-messages" in card and "config_name: eth-meter-multimodal\n" in card
    assert "| `eth-test-8-12-pixel.messages.json` | messages | plain | none |" in card
    example = re.search(r'load_dataset\(DIR, "([a-z-]+)"\)` gives them by phase', card)
    assert example and example[1].endswith("-messages") and f"config_name: {example[1]}\n" in card and "the chat files have their turns instead" in card
    pc_card = (chat_exports["prompt-completion"] / "README.md").read_text()
    assert f"| `eth-test-8-12-meter.prompt-completion.json` | prompt-completion | t5 | sha256 `{hashlib.sha256(SYSTEM.encode()).hexdigest()[:16]}…` ({len(SYSTEM)} characters) |" in pc_card
    chat = datasets.load_dataset(str(out), "eth-meter-multimodal-messages", cache_dir=str(tmp_path))["test"]
    assert chat.num_rows == 1086 and [t["role"] for t in chat[0]["messages"]] == ["user", "assistant"]
    paper = datasets.load_dataset(str(out), "eth-test-8-12-meter-multimodal", cache_dir=str(tmp_path))["test"]
    assert chat[5]["messages"][1]["content"] == paper[5]["forecast"] and "messages" not in paper.column_names
    pc = datasets.load_dataset(str(chat_exports["prompt-completion"]), "eth-test-8-12-pixel-prompt-completion", cache_dir=str(tmp_path))["test"]
    assert pc.num_rows == 181 and pc[0]["prompt"][0] == {"role": "system", "content": SYSTEM}
    assert pc[0]["completion"][0]["role"] == "assistant"


def test_answer_parser_reads_every_assistant_turn_back(chat_exports: dict[str, Path], shared_root: Path) -> None:
    """Every golden record of the 8 eth test files, all six task types: the assistant text of the
    chat record parses to the same value as the paper's forecast text."""
    seen = set()
    for form in CASES:
        for variant in VARIANTS:
            lines = (chat_exports[form] / f"eth-test-8-12-{variant.name}.{form}.json").read_bytes().splitlines()
            golden = (shared_root / "golden/eth-test" / f"eth-test-8-12-{variant.name}.json").read_bytes().splitlines()
            for line, paper in zip(lines, golden, strict=True):
                record, truth = json.loads(line), json.loads(paper)
                got, want = parse_record_answer(record), parse_answer(truth["type"], truth["forecast"])
                assert (got == want).all() if hasattr(got, "shape") else got == want
                assert user_content(record) == user_of(truth["observation"], CASES[form][0])
                seen.add(record["type"])
    assert seen == {"forecast", "destination", "direction", "group", "collision", "mimicry"}


# --------------------------------------------------------------------------- options, errors


def test_dry_run_plans_the_chat_files_and_writes_nothing(cli, eth_ucy_store: Path, tmp_path: Path) -> None:
    """--dry-run with a chat form: the plan names the chat files (records as the JSON plan's), nothing is written."""
    plan = export(cli, eth_ucy_store, tmp_path / "out", "--variants", "meter,pixel-multimodal", "--format", "prompt-completion", "--shards", "2", "--dry-run")
    assert "eth-test-8-12-meter.prompt-completion.json: 181 records" in plan.stdout
    assert "eth-test-8-12-pixel-multimodal.prompt-completion.json: 1,086 records" in plan.stdout and "nothing written" in plan.stdout
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_chat_options_are_refused_one_line(cli, eth_ucy_store: Path, tmp_path: Path) -> None:
    """Chat options without a chat format, an empty system prompt file, a missing one (a path, not a
    prompt): one line, exit 2, nothing written."""
    empty = tmp_path / "empty.txt"
    empty.write_text("\n")
    for extra, problem in (
        (["--system-prompt", "Hi."], "apply to --format messages or prompt-completion"),
        (["--format", "parquet", "--chat-framing", "t5"], "apply to --format messages or prompt-completion"),
        (["--format", "messages", "--system-prompt", empty], "system prompt is empty"),
        (["--format", "messages", "--system-prompt", tmp_path / "sytem.txt"], "no such system prompt file"),
    ):
        result = export(cli, eth_ucy_store, tmp_path / "out", *extra, check=False)
        assert result.returncode == 2 and problem in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr
        assert not (tmp_path / "out").exists()
    assert read_system_prompt("not a file, a prompt") == "not a file, a prompt"
    with pytest.raises(ChatFormError, match="unknown chat framing"):
        ChatForm("messages", "chatml")
