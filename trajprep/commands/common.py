"""Options shared by several commands."""

from __future__ import annotations

from collections.abc import Sequence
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
