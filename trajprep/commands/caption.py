"""``trajprep caption``: a thin shell over :func:`trajprep.captioning.stage.caption_store`."""

from __future__ import annotations

import click

from captions.keys import DEFAULT_MODEL, GenerationSettings
from captions.published import COMPUTABLE, SOURCES
from trajprep.captioning.stage import caption_store
from trajprep.commands.common import store_option


@click.command("caption")
@store_option
@click.option("--datasets", "--dataset", "datasets", multiple=True, help="Datasets to caption (repeat or comma-separate; default: all in the store).")
@click.option("--text", default=None, help="Record this caption (your own words, one line) for the scenes of --dataset, or of its --scene / --image-group: "
              "no model, no image needed (source 'user').")
@click.option("--scene", "scenes", multiple=True, help="With --text: only these scenes of the dataset (every subset; repeat or comma-separate).")
@click.option("--image-group", "image_groups", multiple=True, help="With --text: only the scenes of these image groups (repeat or comma-separate).")
@click.option("--source", type=click.Choice(list(SOURCES)), default=COMPUTABLE, show_default=True, help="Captioner: blip2 (computed, seeded with the paper's texts) or a published-only one.")
@click.option("--model", default=None, help=f"Checkpoint: a local directory or a hub id.  [default: {DEFAULT_MODEL}]")
@click.option("--revision", default=None, help="Hub revision (branch, tag or commit); part of the cache key when given.")
@click.option("--prompt", default=None, help="Text prompt (e.g. 'Question: what is in the scene? Answer:'); default none, as the paper.")
@click.option("--batch-size", type=click.IntRange(min=1), default=8, show_default=True, help="Images per forward pass.")
@click.option("--device", default="auto", show_default=True, help="auto (CUDA if present), cpu, cuda, cuda:1, ...")
@click.option("--dtype", type=click.Choice(["auto", "float16", "bfloat16", "float32"]), default="auto", show_default=True, help="auto: float16 on CUDA, float32 on CPU.")
@click.option("--max-new-tokens", type=click.IntRange(min=1), default=None, help="Generation: longest caption (default: the checkpoint's).")
@click.option("--min-new-tokens", type=click.IntRange(min=0), default=None, help="Generation: shortest caption.")
@click.option("--num-beams", type=click.IntRange(min=1), default=None, help="Generation: beam width (default: the checkpoint's, greedy).")
@click.option("--length-penalty", type=float, default=None, help="Generation: beam-search length penalty.")
@click.option("--repetition-penalty", type=float, default=None, help="Generation: repetition penalty.")
@click.option("--no-repeat-ngram-size", type=click.IntRange(min=0), default=None, help="Generation: forbid repeating n-grams of this size.")
@click.option("--cache", "cache", type=click.Path(dir_okay=False), default=None, help="Caption cache file (default: $TRAJPREP_CACHE/captions.parquet, else ~/.cache/trajprep/captions.parquet).")
@click.option("--recompute", is_flag=True, help="Ignore cached captions (e.g. to compare a model run with the paper's); results still go into the cache.")
def caption(
    store: str,
    datasets: tuple[str, ...],
    source: str,
    model: str | None,
    revision: str | None,
    prompt: str | None,
    batch_size: int,
    device: str,
    dtype: str,
    max_new_tokens: int | None,
    min_new_tokens: int | None,
    num_beams: int | None,
    length_penalty: float | None,
    repetition_penalty: float | None,
    no_repeat_ngram_size: int | None,
    cache: str | None,
    recompute: bool,
    text: str | None = None,
    scenes: tuple[str, ...] = (),
    image_groups: tuple[str, ...] = (),
) -> None:
    """Caption the reference image of every scene in the store into STORE/captions.parquet.

    With --text, record your own caption instead (a dataset without a scene image gets the context
    variants of the corpus this way); a model run keeps such captions (--recompute replaces those of
    scenes with an image).
    """
    names = [n for item in datasets for n in item.split(",") if n]
    if text is not None:
        given = [name for name, value in (("--source", source != COMPUTABLE), ("--model", model), ("--revision", revision), ("--prompt", prompt), ("--recompute", recompute)) if value]
        if given:
            from trajprep.captioning.errors import CaptionError

            raise CaptionError(f"--text records your own caption; {', '.join(given)} choose how a model captions images: give one or the other")
        _caption_text(store, text, names, scenes, image_groups)
        return
    if scenes or image_groups:
        from trajprep.captioning.errors import CaptionError

        raise CaptionError("--scene and --image-group choose the scenes of a --text caption; a model run captions whole datasets (--datasets)")
    settings = GenerationSettings(
        max_new_tokens=max_new_tokens,
        min_new_tokens=min_new_tokens,
        num_beams=num_beams,
        length_penalty=length_penalty,
        repetition_penalty=repetition_penalty,
        no_repeat_ngram_size=no_repeat_ngram_size,
    )
    run = caption_store(
        store,
        datasets=names or None,
        source=source,
        model=model,
        revision=revision,
        prompt=prompt,
        settings=settings,
        batch_size=batch_size,
        device=device,
        dtype=dtype,
        cache=cache,
        recompute=recompute,
    )
    for name, count in run.per_dataset.items():
        user = f", {count.user} keep a user caption" if count.user else ""
        click.echo(f"{name}: {count.scenes} scenes, {count.images} images ({count.from_cache} from cache, {count.computed} computed){user}")
    if run.no_image:
        click.echo(f"{len(run.no_image)} scenes have no image and no caption: {', '.join(run.no_image[:8])}{' ...' if len(run.no_image) > 8 else ''}"
                   " (give one: trajprep caption --text '...' --dataset D [--scene S])")
    click.echo(f"images: {run.images} ({run.from_cache} from cache, of which {run.from_paper} published; {run.computed} computed)")
    if run.paper_identical or run.paper_different:
        click.echo(f"recomputed vs published: {run.paper_identical} identical, {run.paper_different} different")
    click.echo(f"cache: {run.cache_file}")
    click.echo(f"captions: {run.store_file}")


def _caption_text(store: str, text: str, datasets: list[str], scenes: tuple[str, ...], image_groups: tuple[str, ...]) -> None:
    from trajprep.captioning.user import caption_text
    from trajprep.commands.common import names

    run = caption_text(store, text, datasets, scenes=names(scenes), image_groups=names(image_groups))
    for dataset, keys in run.scenes.items():
        shown = ", ".join(keys[:8]) + (" ..." if len(keys) > 8 else "")
        click.echo(f"{dataset}: {len(keys)} scenes captioned with your text (source user): {shown}")
    click.echo(f"captions: {run.store_file}")
