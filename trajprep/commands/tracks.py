"""``trajprep tracks export``: a thin shell over :mod:`trajprep.interchange.export`."""

from __future__ import annotations

import click

from trajprep.commands.common import names, prune_option, report_others, store_option
from trajprep.splits import SPLIT_HELP


@click.group("tracks")
def tracks_group() -> None:
    """A store's tracks in interchange formats (TrajNet++ ndjson, sgan text); docs/interchange.md."""


def _decimals(value: str | None) -> int | None | str:
    if value is None:
        return "default"
    if value == "exact":
        return None
    if not value.isdigit() or int(value) > 15:
        raise click.BadParameter(f"{value!r}: an integer 0..15 or 'exact'", param_hint="--decimals")
    return int(value)


@tracks_group.command("export")
@store_option
@click.option("--out", "out", type=click.Path(file_okay=False), required=True, help="Output directory (one file per scene file, manifest.json).")
@click.option("--format", "file_format", type=click.Choice(["trajnetpp", "sgan"]), default="trajnetpp", show_default=True,
              help="trajnetpp: TrajNet++ ndjson (scene + track rows); sgan: frame<TAB>agent<TAB>x<TAB>y text.")
@click.option("--split", metavar="SPLIT", default=None, help="Split whose folds and phases to write (files under OUT/<fold>/<phase>/). " + SPLIT_HELP)
@click.option("--folds", multiple=True, help="Folds of --split (repeat or comma-separate; default: all).")
@click.option("--phases", multiple=True, help="Phases of --split (repeat or comma-separate; default: all).")
@click.option("--dataset", "datasets", multiple=True, help="Whole datasets instead of a split (repeat or comma-separate; default without --split: every dataset of the store).")
@click.option("--decimals", default=None, help="Round positions to this many decimals, or 'exact' (default: 2 for trajnetpp as TrajNet++ writes, exact for sgan).")
@click.option("--min-peds", type=click.IntRange(min=1), default=None,
              help="trajnetpp scenes: windows with at least this many pedestrians (default: as `trajprep export`, 2; trajnet: 1).")
@prune_option
def export(store: str, out: str, file_format: str, split: str | None, folds: tuple[str, ...], phases: tuple[str, ...],
           datasets: tuple[str, ...], decimals: str | None, min_peds: int | None, prune: bool) -> None:
    """Write a split's phases (--split) or whole datasets (--dataset) as TrajNet++ ndjson or sgan text.

    Files another selection wrote into --out are kept (and listed in manifest.json); --prune removes them."""
    from dataclasses import replace

    from trajprep.errors import TrajprepError
    from trajprep.interchange.export import TracksExportOptions, export_dataset_tracks, export_split_tracks

    window = None
    if min_peds is not None:
        from trajprep.corpus.export import default_window
        from trajprep.windows import WindowOptions

        window = replace(default_window(split) if split else WindowOptions(), min_peds=min_peds)
    options = TracksExportOptions(format=file_format, decimals=_decimals(decimals), window=window)
    if split is not None and datasets:
        raise TrajprepError("--split and --dataset choose different things; give one of them")
    if split is None and (folds or phases):
        raise TrajprepError("--folds and --phases need --split")
    if split is not None:
        manifest = export_split_tracks(store, out, split, names(folds) or None, names(phases) or None, options, prune=prune)
    else:
        manifest = export_dataset_tracks(store, out, names(datasets) or None, options, prune=prune)
    latest = manifest["exports"][-1]
    totals = latest["totals"]
    scenes = f", {totals['scenes']:,} scenes" if file_format == "trajnetpp" else ""
    click.echo(f"wrote {totals['files']} {file_format} files ({totals['rows']:,} track rows{scenes}) to {out}")
    this_run = set(latest["files"])
    report_others(out, [f for f in manifest["files"] if f not in this_run], manifest["removed"])
