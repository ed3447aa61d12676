"""The captioner: any transformers image-to-text checkpoint (BLIP-2 by default), batched, on CPU or CUDA.

Imports torch and transformers, so the rest of the package imports this module only when a caption
actually has to be computed (a full cache hit never loads a model, or even torch).

>>> cap = Captioner.load("/path/to/blip2-opt-6.7b")                      # doctest: +SKIP
>>> cap.caption([PIL.Image.open("eth-ucy/image/seq_eth_reference.png")])  # doctest: +SKIP
['a view of people walking on the snow covered ground.']
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import transformers
from PIL import Image
from transformers import AutoModelForImageTextToText, AutoProcessor

from captions.errors import CaptionModelError, ModelNotFoundError
from captions.keys import DEFAULT_MODEL, DTYPE_NAMES, GenerationSettings
from captions.locate import ModelLocation, how_to_fix, locate_model
from captions.postprocess import postprocess

DTYPES: dict[str, torch.dtype] = {name: getattr(torch, name) for name in DTYPE_NAMES}  # one list with the cache keys


def resolve_device(device: str | None) -> str:
    """``None``/``auto``: CUDA when present, else CPU."""
    if device in (None, "auto"):
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise CaptionModelError(f"--device {device}: no CUDA device is visible (torch {torch.__version__})")
    return device


def resolve_dtype(dtype: str | None, device: str) -> torch.dtype:
    """``None``/``auto``: float16 on CUDA (as the paper), float32 elsewhere (CPU half precision is slow and lossy).

    The same rule as :func:`captions.keys.resolve_dtype_name`, which names the dtype in cache keys.
    """
    if dtype in (None, "auto"):
        return torch.float16 if device.startswith("cuda") else torch.float32
    if dtype not in DTYPES:
        raise CaptionModelError(f"--dtype {dtype}: choose from auto, {', '.join(DTYPES)}")
    return DTYPES[dtype]


def _token_text(token: object) -> str:
    return str(getattr(token, "content", token))


def check_image_tokens(processor: object, model: torch.nn.Module) -> None:
    """Make a BLIP-2 checkpoint actually look at the image, or fail loudly.

    Current transformers (5.x, and late 4.x) BLIP-2 places the Q-Former outputs at ``<image>`` tokens: the processor must
    know ``num_query_tokens`` (to insert them), the tokenizer must have ``<image>``, and the config must
    name its id in ``image_token_index``. Checkpoints saved before that lack some of it, and then the
    model silently captions the prompt alone. Missing pieces are filled in from the config; conflicting
    ones raise :class:`CaptionModelError`.
    """
    config = model.config
    if getattr(config, "model_type", None) != "blip-2":
        return
    n_query = config.num_query_tokens
    if getattr(processor, "num_query_tokens", None) is None:
        processor.num_query_tokens = n_query
    elif processor.num_query_tokens != n_query:
        raise CaptionModelError(f"processor num_query_tokens={processor.num_query_tokens} but the model has {n_query} query tokens")
    tokenizer = processor.tokenizer
    token = _token_text(getattr(processor, "image_token", "<image>"))
    token_id = tokenizer.convert_tokens_to_ids(token)
    if token_id is None or token_id == tokenizer.unk_token_id:
        raise CaptionModelError(f"the tokenizer has no image token {token!r}")
    if config.image_token_index is None:
        config.image_token_index = token_id
        if token_id >= model.get_input_embeddings().num_embeddings:
            # The row's value never matters: generate() overwrites image-token embeddings with the image.
            model.resize_token_embeddings(len(tokenizer), mean_resizing=False)
    elif config.image_token_index != token_id:
        raise CaptionModelError(f"config image_token_index={config.image_token_index} but the tokenizer's {token!r} is {token_id}")


class Captioner:
    """A loaded checkpoint plus the prompt and generation settings it captions with."""

    def __init__(
        self,
        processor: object,
        model: torch.nn.Module,
        *,
        device: str,
        dtype: torch.dtype,
        prompt: str | None = None,
        settings: GenerationSettings = GenerationSettings(),
        commit: str | None = None,
    ) -> None:
        self.processor = processor
        self.model = model
        self.device = device
        self.dtype = dtype
        self.prompt = prompt or None
        self.settings = settings
        self.commit = commit
        check_image_tokens(processor, model)

    @classmethod
    def load(
        cls,
        model: str = DEFAULT_MODEL,
        *,
        revision: str | None = None,
        device: str | None = None,
        dtype: str | None = None,
        prompt: str | None = None,
        settings: GenerationSettings = GenerationSettings(),
        location: ModelLocation | None = None,
    ) -> "Captioner":
        """Load ``model`` (local directory or hub id) on ``device`` in ``dtype`` (``None``: automatic).

        ``location``: the result of :func:`captions.locate.locate_model` when the caller already has it.
        """
        location = location or locate_model(model, revision)
        device = resolve_device(device)
        torch_dtype = resolve_dtype(dtype, device)
        kwargs = {"revision": revision, "local_files_only": location.local_files_only}
        try:
            processor = AutoProcessor.from_pretrained(location.source, **kwargs)
            network = AutoModelForImageTextToText.from_pretrained(location.source, dtype=torch_dtype, **kwargs)
        except OSError as exc:
            raise ModelNotFoundError(f"--model {model}: incomplete checkpoint ({exc}). To fix: {how_to_fix(model)}") from exc
        except ValueError as exc:  # e.g. "Unrecognized configuration class": not an image-to-text model
            raise CaptionModelError(f"--model {model}: cannot be loaded as an image-to-text model ({exc})") from exc
        network.to(device).eval()
        return cls(processor, network, device=device, dtype=torch_dtype, prompt=prompt, settings=settings, commit=location.commit)

    @property
    def software(self) -> str:
        """Versions and numerics that produced the captions (recorded with each computed caption)."""
        return f"transformers {transformers.__version__} torch {torch.__version__} {self.device} {str(self.dtype).removeprefix('torch.')}"

    def prepare(self, images: Sequence[Image.Image]) -> transformers.BatchFeature:
        """The model inputs for ``images`` (and the prompt, repeated once per image), on the device."""
        rgb = [image if image.mode == "RGB" else image.convert("RGB") for image in images]
        # One prompt per image: a single string would make the processor emit one text row for the whole batch.
        text = [self.prompt] * len(rgb) if self.prompt else None
        inputs = self.processor(images=rgb, text=text, return_tensors="pt")
        return inputs.to(self.device, dtype=self.dtype)

    @torch.inference_mode()
    def generate(self, images: Sequence[Image.Image]) -> list[str]:
        """Decoded model output for one batch, before post-processing (the prompt itself is dropped)."""
        inputs = self.prepare(images)
        output = self.model.generate(**inputs, **self.settings.to_kwargs())
        prompt_ids = inputs.get("input_ids")
        if prompt_ids is not None and output.shape[1] >= prompt_ids.shape[1] and bool((output[:, : prompt_ids.shape[1]] == prompt_ids).all()):
            output = output[:, prompt_ids.shape[1]:]  # decoder-only models echo the prompt
        return self.processor.batch_decode(output, skip_special_tokens=True)

    def caption(self, images: Sequence[Image.Image], names: Sequence[str] | None = None) -> list[str]:
        """Captions of one batch, post-processed as the paper; an empty caption raises (naming the image)."""
        captions = []
        for i, raw in enumerate(self.generate(images)):
            text = postprocess(raw)
            if text is None:
                name = names[i] if names else f"image {i} of the batch"
                raise CaptionModelError(f"{name}: the model produced an empty caption (raw output {raw!r}); try other generation settings (--min-new-tokens)")
            captions.append(text)
        return captions
