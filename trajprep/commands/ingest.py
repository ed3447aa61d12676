"""``trajprep ingest``."""

from __future__ import annotations

from pathlib import Path

import click

from trajprep.commands.common import data_option
from trajprep.ingest import VERIFY_MODES
from trajprep.ingest import ingest as run_ingest
from trajprep.paths import resolve_data_root
from trajprep.readers import DATASETS, IngestOptions
from trajprep.readers.gcs import GcsOptions


@click.command("ingest")
@data_option
@click.option("--out", "out", type=click.Path(file_okay=False), default="store", show_default=True, help="Track store to write.")
@click.option("--overwrite", is_flag=True, help="Rebuild even if inputs are unchanged (and drop datasets not named).")
@click.option("--gcs-max-frame", type=int, default=GcsOptions.max_frame, show_default=True, help="GCS: keep frames <= this (the labelled range); -1 keeps all.")
@click.option("--verify-data", type=click.Choice(VERIFY_MODES), default="note", show_default=True,
              help="First compare the needed files with the pinned manifest (trajprep data check, sizes): note the first problem, stop on it (error; a dataset without a pinned manifest, a spec, is named as not verified), or skip.")
@click.option("--spec", "specs", multiple=True, type=click.Path(dir_okay=False),
              help="A dataset described in a TOML spec file (docs/own-data.md), or the name of a spec shipped with trajprep (eth-ucy, trajnet2018); repeat for several. Alone: only the spec datasets.")
@click.argument("datasets", nargs=-1, type=click.Choice(DATASETS))
def ingest(data: str | None, out: str, overwrite: bool, gcs_max_frame: int, verify_data: str, specs: tuple[str, ...], datasets: tuple[str, ...]) -> None:
    """Read DATASETS (default: all of them; with --spec, none) and the --spec datasets into one parquet track store."""
    import warnings

    from trajprep.errors import SkippedInputWarning
    from trajprep.readers import READERS

    readers = READERS
    if specs:
        from trajprep.readers.spec import SpecError, load_spec
        from trajprep.readers.spec_reader import spec_reader

        from trajprep.specs import spec_path

        loaded = [load_spec(spec_path(arg)) for arg in specs]
        for i, spec in enumerate(loaded):
            if spec.name in {s.name for s in loaded[:i]}:
                raise SpecError(spec.path, "name", f"{spec.name!r} is the name of another --spec too")
        readers = (*READERS, *(spec_reader(spec) for spec in loaded))
        datasets = (*datasets, *(spec.name for spec in loaded))
    root = resolve_data_root(data)  # after the specs: a spec's own problem is said first
    # each flag sets an option of one reader: only that dataset is re-ingested when it changes
    options = IngestOptions({"gcs": GcsOptions(max_frame=None if gcs_max_frame < 0 else gcs_max_frame)})
    with warnings.catch_warnings(record=True) as notes:
        warnings.simplefilter("always", SkippedInputWarning)
        try:
            result = run_ingest(root, Path(out), datasets or DATASETS, options, overwrite=overwrite, verify_data=verify_data, readers=readers)
        finally:  # the notes come first, also when a reader then fails (the data check may say why)
            for note in notes:
                if issubclass(note.category, SkippedInputWarning):
                    click.echo(f"note: {note.message}", err=True)
                else:
                    warnings.showwarning(note.message, note.category, note.filename, note.lineno)
    for name in result.unchanged:
        click.echo(f"{name}: inputs unchanged, nothing to do (use --overwrite to rebuild)")
    for name in result.ingested:
        meta = result.manifest["datasets"][name]
        click.echo(f"{name}: {meta['scenes']} scene files, {meta['agents']} agents, {meta['rows']} rows")
    click.echo(f"store: {result.store}")
