"""Options and helpers shared by several commands."""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Sequence
from pathlib import Path

import click

data_option = click.option(
    "--data",
    "data",
    type=click.Path(file_okay=False),
    default=None,
    help="Dataset root (default: $TRAJPREP_DATA, else ../shared/datasets).",
)
store_option = click.option(
    "--store",
    "store",
    type=click.Path(file_okay=False),
    default="store",
    show_default=True,
    help="Track store directory (written by `trajprep ingest`).",
)


def names(given: tuple[str, ...]) -> list[str]:
    """Values of a repeatable option, each maybe comma-separated: in order, without repeats.

    >>> names(("eth,hotel", "eth", " univ "))
    ['eth', 'hotel', 'univ']
    """
    return list(dict.fromkeys(n.strip() for value in given for n in value.split(",") if n.strip()))


_ENV_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def api_key_from_env(name: str) -> str | None:
    """The API key in the environment variable ``name`` (None, said on stderr, when it is unset)."""
    from trajprep.zero.errors import ZeroShotError

    if not _ENV_NAME.fullmatch(name):
        # never echo it: someone may have passed the key itself
        raise ZeroShotError("--api-key-env takes the NAME of an environment variable (e.g. OPENAI_API_KEY), not a key")
    api_key = os.environ.get(name) or None
    if api_key is None:
        click.echo(f"note: ${name} is not set: sending no API key", err=True)
    return api_key


def client_summary(head: str, stats) -> str:
    """The figures line of a server client's run (zero-shot, predict): ``head`` (what finished), then
    requests, tokens and 429s re-sent."""
    text = (
        f"{head}, {stats.requests:,} requests, "
        f"{stats.tokens:,} tokens ({stats.prompt_tokens:,} prompt + {stats.completion_tokens:,} completion)"
    )
    if stats.rate_limited:
        text += f", {stats.rate_limited:,} rate-limited (429) re-sent"
    return text


def counts_in_order(counts: dict[str, int], order: Sequence[str]) -> str:
    """``"3 valid, 1 empty"``: counts by name, the names of ``order`` first in its order, others after."""
    names = sorted(counts, key=lambda r: (order.index(r) if r in order else len(order), r))
    return ", ".join(f"{counts[r]:,} {r}" for r in names)


class ClientProgress:
    """Progress of a server client's run (zero-shot, predict) with its figures beside the counts
    (trajprep.progress: a bar on a terminal, else a line per 10 % or 30 s)."""

    def __init__(self, mode: str, stage: str, unit: str, postfix: Callable[[object], str]) -> None:
        self.mode = mode
        self.stage = stage
        self.unit = unit
        self.postfix = postfix
        self._bar = None

    def start(self, stats) -> None:
        if self.mode != "off" and stats.todo:
            from trajprep.progress import StageProgress

            self._bar = StageProgress(self.stage, total=stats.todo, unit=self.unit, mode=self.mode)

    def update(self, stats, finished: bool) -> None:
        if self._bar is None:
            return
        self._bar.set_postfix(self.postfix(stats))
        if finished:
            self._bar.update(1)

    def say(self, text: str) -> None:
        """One line on stderr, above the bar when there is one."""
        if self._bar is not None:
            self._bar.write(text)
        else:
            click.echo(text, err=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


# The one rule for output folders (docs/reliability.md): a run keeps what another selection wrote in
# its --out; --prune removes it. Every command that writes an output folder takes this option and
# ends with report_others.
prune_option = click.option(
    "--prune",
    is_flag=True,
    help="After this run's files are in place, remove the files trajprep wrote in --out for other selections "
    "(each removed file is printed). Default: keep them.",
)


def report_others(out: Path | str, kept: Sequence[str], removed: Sequence[str], what: str = "file") -> None:
    """Say what became of the files of other selections: each removed one on stdout, the kept ones
    counted in one note on stderr."""
    for rel in removed:
        click.echo(f"removed {Path(out) / rel}")
    if kept:
        plural = "" if len(kept) == 1 else "s"
        click.echo(f"note: kept {len(kept)} {what}{plural} of other selections in {out} (--prune removes them)", err=True)
