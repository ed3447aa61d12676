"""``trajprep label``."""

from __future__ import annotations

import click

from labels import PROFILES
from trajprep.eval.groups import eth_group_scores, format_group_scores, require_eth
from trajprep.labelling import format_distribution, run_label
from trajprep.commands.common import store_option
from trajprep.errors import SplitError
from trajprep.splits import get_split
from trajprep.store import TrackStore


def _choose(given: tuple[str, ...], allowed: tuple[str, ...], what: str, split: str) -> list[str]:
    """Repeated or comma-separated values, in the given order; all of ``allowed`` when none given."""
    names = [n.strip() for value in given for n in value.split(",") if n.strip()] or list(allowed)
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise SplitError(f"{split} has no {what} {', '.join(map(repr, unknown))}; {what}s: {', '.join(allowed)}")
    return list(dict.fromkeys(names))


@click.command("label")
@store_option
@click.option("--split", "split", default="leave-one-out", show_default=True, help="Split whose phases to label.")
@click.option("--folds", "folds", multiple=True, help="Folds (repeat or comma-separate; default: all of the split).")
@click.option("--phases", "phases", multiple=True, help="Phases (repeat or comma-separate; default: all of the split).")
@click.option("--profile", type=click.Choice(list(PROFILES)), default="lmtraj", show_default=True, help="Label thresholds: the paper's (lmtraj) or with its quirks fixed (corrected).")
@click.option("--score", is_flag=True, help="Also score the group labeler of both profiles against ETH's human group annotations (needs `trajprep ingest eth`).")
def label(store: str, split: str, folds: tuple[str, ...], phases: tuple[str, ...], profile: str, score: bool) -> None:
    """Window and pseudo-label a split; write STORE/labels/<split>/<profile>/<fold>-<phase>.parquet."""
    track_store = TrackStore.open(store)
    spec = get_split(split, store=track_store)
    chosen_folds = _choose(folds, spec.folds, "fold", split)
    chosen_phases = _choose(phases, spec.phases, "phase", split)
    if score:
        require_eth(track_store)  # fail before the (longer) labelling, not after it
    for done in run_label(track_store, split, chosen_folds, chosen_phases, profile):
        click.echo(f"{done.fold} {done.phase}: {done.targets} targets ({profile}) -> {done.path}")
        for line in format_distribution(done.distribution):
            click.echo(line)
    if score:
        click.echo("group labels vs ETH human group annotations (official release, groups.txt):")
        for line in format_group_scores(eth_group_scores(track_store, list(PROFILES))):
            click.echo("  " + line)
