"""Every ``trajprep`` command in the README and docs/ is a command the CLI accepts as written.

The README and each page of docs/ show commands in fenced shell blocks. These tests collect every
``trajprep ...`` line of those blocks (also written ``$T``, ``"$T"``, ``.venv/bin/trajprep`` or
``python -m trajprep``; continuation lines joined, comments and shell operators cut, a
``"${NAME:-default}"`` value read as its default) and parse each with the real click CLI: the
subcommand exists, every option is one it has, required arguments are there and values have their
types. A renamed option or a removed command fails here, naming the page
and the line. Options whose value is a path that must exist are accepted when only the path is
missing (the pages name files the reader makes earlier). The worked examples also *run* as written:
docs/own-data.md's block in ``tests/test_spec.py::test_docs_example_end_to_end``, and the README's
own-data commands are checked here to be that block's commands, word for word.
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path

import click
import pytest

from trajprep.cli import cli as main

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([\w-]*)[ \t]*\n(.*?)^```", re.S | re.M)
SHELL = ("bash", "sh", "shell", "console")
# a bare fence holds usage lines and diagrams too: only its lines that start with a launcher count
LAUNCHERS = ("trajprep", "$T", "${T}", ".venv/bin/trajprep", "$VENV/bin/trajprep", "python -m trajprep",
             ".venv/bin/python -m trajprep")


@dataclass(frozen=True)
class DocCommand:
    page: Path
    line: int
    args: tuple[str, ...]

    def __str__(self) -> str:
        return f"{self.page.relative_to(REPO)}:{self.line}: trajprep {' '.join(self.args)}"


def _logical_lines(block: str, first_line: int) -> list[tuple[int, str]]:
    """The block's lines with backslash continuations joined, each with its first line number."""
    out: list[tuple[int, str]] = []
    pending, start = "", first_line
    for i, raw in enumerate(block.splitlines()):
        if not pending:
            start = first_line + i
        if raw.rstrip().endswith("\\"):
            pending += raw.rstrip()[:-1] + " "
            continue
        out.append((start, pending + raw))
        pending = ""
    if pending:
        out.append((start, pending))
    return out


# "${SAMPLES:-20}": a knob the page names (tests run the block cheaper), parsed as its default
DEFAULTED = re.compile(r"\$\{\w+:-([^}]*)\}")


def _trajprep_args(line: str) -> list[list[str]]:
    """Each trajprep invocation on one shell line (after ``&&``, ``;``, ``|`` or ``$(``), as words."""
    try:
        words = shlex.split(DEFAULTED.sub(r"\1", line), comments=True, posix=True)
    except ValueError:  # an unbalanced quote: not a shell line (a table, prose)
        return []
    found: list[list[str]] = []
    i = 0
    while i < len(words):
        w = words[i].removeprefix("$(").strip('"')
        two = " ".join(words[i:i + 2]) if i + 1 < len(words) else ""
        three = " ".join(words[i:i + 3]) if i + 2 < len(words) else ""
        skip = 0
        if w in ("trajprep", "$T", "${T}") or w.endswith("/bin/trajprep"):
            skip = 1
        elif two in ("python -m trajprep",) or (three.endswith("-m trajprep") and "python" in words[i]):
            skip = 2 if two == "python -m trajprep" else 3
        if skip and (i == 0 or words[i - 1] in ("&&", ";", "|", "||", "then", "do", "time", "exec") or "=" in words[i - 1] or words[i].startswith("$(")):
            args: list[str] = []
            j = i + skip
            while j < len(words) and words[j] not in ("&&", ";", "|", "||", ">", ">>", "2>&1", "2>", "&"):
                args.append(words[j].rstrip(")"))
                j += 1
            found.append(args)
            i = j
        else:
            i += 1
    return found


def doc_commands() -> list[DocCommand]:
    commands: list[DocCommand] = []
    for page in PAGES:
        text = page.read_text()
        for m in FENCE.finditer(text):
            first = text.count("\n", 0, m.start(2)) + 1
            for number, line in _logical_lines(m.group(2), first):
                if m.group(1) and m.group(1) not in SHELL:
                    break  # python, toml, json: not shell
                if not m.group(1) and not line.lstrip().startswith(LAUNCHERS):
                    continue
                if re.search(r"\[--|\[[A-Z]|\s\.\.\.(\s|$)", line):
                    continue  # a usage line ("[--data DIR]", "a|b", "..."): syntax, not a command
                for args in _trajprep_args(line):
                    if args:
                        commands.append(DocCommand(page, number, tuple(args)))
    return commands


def parse_as_cli(args: tuple[str, ...]) -> None:
    """Parse ``trajprep ARGS`` with the real click commands, without running them."""
    cmd: click.Command = main
    ctx: click.Context | None = None
    name, rest = "trajprep", list(args)
    while True:
        ctx = cmd.make_context(name, rest, parent=ctx, resilient_parsing=False)
        if not isinstance(cmd, click.Group):
            return
        remaining = [*getattr(ctx, "_protected_args", []), *ctx.args] if hasattr(ctx, "_protected_args") else [*ctx.protected_args, *ctx.args]
        if not remaining:
            raise click.UsageError(f"{name}: no subcommand", ctx)
        name, sub, rest = cmd.resolve_command(ctx, remaining)
        assert sub is not None
        cmd = sub


COMMANDS = doc_commands()


def test_the_pages_show_commands() -> None:
    """The collector finds the commands: the README's own-data three and many on the docs pages (a
    collector that found nothing would pass every parse below)."""
    readme = [c for c in COMMANDS if c.page.name == "README.md" and c.page.parent == REPO]
    assert [c.args[0] for c in readme] == ["ingest", "export", "tokenizer"]
    assert len(COMMANDS) > 40
    assert len({c.page for c in COMMANDS}) >= 8


@pytest.mark.parametrize("command", COMMANDS, ids=str)
def test_every_documented_command_parses(command: DocCommand) -> None:
    """The command exists and its options and values are the CLI's own (see the module docstring)."""
    try:
        parse_as_cli(command.args)
    except click.BadParameter as exc:
        # a path option or argument that must exist: the page made that file in an earlier step
        if "does not exist" not in str(exc.message):
            pytest.fail(f"{command}\n  {exc.format_message()}")
    except click.exceptions.Exit:
        pass  # --help, --version
    except click.UsageError as exc:
        pytest.fail(f"{command}\n  {exc.format_message()}")


def test_readme_own_data_commands_are_the_tested_worked_example() -> None:
    """The README's three own-data commands are, word for word, the first three commands of
    docs/own-data.md's worked example, which tests/test_spec.py runs as written."""
    own = [c.args for c in COMMANDS if c.page.name == "own-data.md"]
    readme = [c.args for c in COMMANDS if c.page == REPO / "README.md"]
    assert readme == own[: len(readme)]


@pytest.mark.slow
def test_readme_demo_runs_as_written(tmp_path: Path, shared_root: Path) -> None:
    """The README's first command, ``bash scripts/demo.sh``, as a newcomer runs it (only its output
    folder moved, with the variable the README names): it ends with exit 0, the eth test file is the
    paper's golden file byte for byte, the train file the paper's trainer reads is there with its
    6,110,845 records, and the tokenizer and the trainer's config are written. The ~11 GB it writes
    are removed afterwards."""
    import os
    import subprocess
    import sys

    out = tmp_path / "out"
    env = {**os.environ, "TRAJPREP_OUT": str(out), "TRAJPREP_VENV": sys.prefix}
    try:
        run = subprocess.run(["bash", "scripts/demo.sh"], cwd=REPO, env=env, capture_output=True, text=True, timeout=1500)
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-4000:]
        corpus = out / "datasets" / "preprocessed"
        golden = shared_root / "golden" / "eth-test" / "eth-test-8-12-meter.json"
        assert (corpus / "eth-test-8-12-meter.json").read_bytes() == golden.read_bytes()
        with open(corpus / "eth-train-8-12-meter-multimodal.json", "rb") as f:
            records = sum(chunk.count(b"\n") for chunk in iter(lambda: f.read(1 << 24), b""))
        assert records == 6_110_845
        assert (out / "tokenizer" / "tokenizer.json").is_file() and (corpus / "lmtraj-config-meter.json").is_file()
        assert "done:" in run.stdout
    finally:
        import shutil

        shutil.rmtree(out, ignore_errors=True)
