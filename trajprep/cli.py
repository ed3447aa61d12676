"""The ``trajprep`` command: a thin shell over the library (one module per command in ``commands/``)."""

from __future__ import annotations

import gc
import importlib
import os
import sys

# trajprep's BLAS products are tiny (2x2 rotations, 3x3 homographies, 12x3 fits): OpenBLAS threads
# would only spin between them, taking a core from the export's own threads. Set before numpy loads;
# an explicit setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import click  # noqa: E402

from trajprep import __version__  # noqa: E402
from trajprep.errors import TrajprepError  # noqa: E402

# command name = module in trajprep.commands -> name of the click command (or group) object it defines
COMMANDS: dict[str, str] = {
    "eval": "eval_group",
    "stats": "stats",
    "ingest": "ingest",
    "label": "label",
    "plot": "plot",
    "caption": "caption",
    "tokenizer": "tokenizer",
    "export": "export",
}


class LazyGroup(click.Group):
    """Imports a command's module only when that command runs (``trajprep export`` does not pay
    for the imports of ``eval``, ``caption``, …); ``--help`` imports them all to list them."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        command = getattr(importlib.import_module(f"trajprep.commands.{name}"), COMMANDS[name])
        # The modules just imported live as long as the process: keep the garbage collector from
        # walking their objects again and again (a full pass over numpy + polars is ~15 ms).
        gc.freeze()
        return command


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="trajprep")
def cli() -> None:
    """Turn pedestrian-trajectory datasets into the LMTraj question-answering corpus.

    Pipeline: ingest -> caption -> label -> export -> tokenizer train (-> eval, plot, stats).
    """


def main(argv: list[str] | None = None) -> None:
    """Entry point: trajprep's own errors print as one line (no traceback) and exit with status 2."""
    try:
        cli.main(args=argv, prog_name="trajprep", standalone_mode=False)
    except TrajprepError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
