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
from labels import LabelError  # noqa: E402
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
    "zero-shot": "zero_shot",
    "predict": "predict",
    "data": "data_group",
    "tracks": "tracks_group",
    "store": "store_group",
}


class LazyGroup(click.Group):
    """Imports a command's module only when that command runs (``trajprep export`` does not pay
    for the imports of ``eval``, ``caption``, …); ``--help`` imports them all to list them."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        # a command's module is its name as an identifier (zero-shot -> trajprep/commands/zero_shot.py)
        command = getattr(importlib.import_module(f"trajprep.commands.{name.replace('-', '_')}"), COMMANDS[name])
        # The modules just imported live as long as the process: keep the garbage collector from
        # walking their objects again and again (a full pass over numpy + polars is ~15 ms).
        gc.freeze()
        return command


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="trajprep")
@click.option("--debug", is_flag=True, help="Show the traceback of an unexpected error (a bug).")
def cli(debug: bool) -> None:
    """Turn pedestrian-trajectory datasets into the LMTraj question-answering corpus.

    Pipeline: ingest -> caption -> label -> export -> tokenizer train (-> eval, plot, stats).
    """


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that ``finally`` blocks remove temporary files."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated()


GROUPS = ("eval", "plot", "tokenizer", "zero-shot", "data", "tracks", "store")  # commands whose subcommand names the work


def _command_name(args: list[str]) -> str:
    words = [a for a in args if not a.startswith("-")]
    return " ".join(["trajprep", *words[: 2 if words[:1] and words[0] in GROUPS else 1]])


def main(argv: list[str] | None = None) -> None:
    """Entry point. trajprep's own errors and refused writes print one line and exit 2; Ctrl-C exits
    130, SIGTERM 143 (temporary files removed on the way out); anything else is a bug: one line
    naming the command (and the file, where known) and exit 1, the traceback with ``--debug``."""
    import signal

    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args  # accepted anywhere on the line, not only before the command
    args = [a for a in args if a != "--debug"]
    signal.signal(signal.SIGTERM, _terminate)
    try:
        cli.main(args=args, prog_name="trajprep", standalone_mode=False)
    except (TrajprepError, LabelError) as exc:  # labels/ is a library of its own (its errors are ValueErrors)
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except (click.exceptions.Abort, KeyboardInterrupt):
        click.echo("interrupted", err=True)
        sys.exit(130)
    except Terminated:
        click.echo("terminated", err=True)
        sys.exit(143)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except OSError as exc:
        from trajprep.outputs import WRITE_ERRORS

        where = exc.filename or "?"
        if exc.errno in WRITE_ERRORS or isinstance(exc, (FileNotFoundError, IsADirectoryError, NotADirectoryError)):
            # the environment, not a bug: a full disk, a read-only mount, a permission, a vanished path
            click.echo(f"error: {where}: {exc.strerror or exc}", err=True)
            sys.exit(2)
        _bug(args, exc, debug)
    except Exception as exc:
        _bug(args, exc, debug)


def _bug(args: list[str], exc: Exception, debug: bool) -> None:
    notes = "; ".join(getattr(exc, "__notes__", []) or [])
    where = f" ({notes})" if notes else ""
    if debug:
        import traceback

        traceback.print_exc()
    click.echo(
        f"error: {_command_name(args)}: unexpected {type(exc).__name__}: {exc}{where} -- this is a bug in trajprep; "
        + ("the traceback is above" if debug else "re-run with --debug for the traceback"),
        err=True,
    )
    sys.exit(1)
