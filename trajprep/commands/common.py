"""Options shared by several commands."""

from __future__ import annotations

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
