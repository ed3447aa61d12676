"""A tiny randomly initialised BLIP-2 checkpoint (for tests and the CPU benchmark), built offline in a second.

It has every part of the real one — ViT vision encoder, Q-Former, OPT decoder (:class:`Blip2Config`),
a word-level fast tokenizer that prepends ``</s>`` as OPT's does, a :class:`BlipImageProcessor` — at a width of 32, and is
saved with ``save_pretrained`` so it loads through exactly the code a user runs
(``trajprep caption --model DIR``).

>>> path = build_tiny_blip2(Path("tiny-blip2"))   # doctest: +SKIP
"""

from __future__ import annotations

from pathlib import Path

# A small caption vocabulary, so the random model's output decodes to words.
WORDS = (
    "a an the of on in at to and with next front around near view group crowd people person pedestrians "
    "walking standing sitting street sidewalk road plaza square building buildings station hall campus "
    "snow covered ground large busy open area cars trees bench shop entrance crossing"
).split()
SPECIALS = ("<pad>", "</s>", "<unk>")  # ids 0, 1, 2; </s> doubles as BOS and EOS, as in OPT
IMAGE_TOKEN = "<image>"


def build_tiny_blip2(
    out: Path,
    *,
    seed: int = 0,
    width: int = 32,
    image_size: int = 32,
    num_query_tokens: int = 4,
    legacy: bool = False,
) -> Path:
    """Save a random tiny BLIP-2 checkpoint (model, tokenizer, image processor) into ``out``; return it.

    ``legacy`` saves it as older BLIP-2 checkpoints were saved: no ``<image>`` token in the
    tokenizer, no ``num_query_tokens`` in the processor, no ``image_token_index`` in the config — the
    combination with which BLIP-2 silently ignores the image unless the loader repairs it.
    """
    import torch
    from tokenizers import Tokenizer, models, pre_tokenizers, processors
    from transformers import Blip2Config, Blip2ForConditionalGeneration, Blip2Processor, BlipImageProcessor, PreTrainedTokenizerFast

    out = Path(out)
    vocab = {token: i for i, token in enumerate([*SPECIALS, *WORDS])}
    pad_id, eos_id = vocab["<pad>"], vocab["</s>"]
    backend = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    backend.pre_tokenizer = pre_tokenizers.Whitespace()
    # OPT prepends </s> as BOS to every text; do the same so prompts are encoded like the real model's.
    backend.post_processor = processors.TemplateProcessing(single="</s> $A", special_tokens=[("</s>", eos_id)])
    tokenizer = PreTrainedTokenizerFast(tokenizer_object=backend, bos_token="</s>", eos_token="</s>", pad_token="<pad>", unk_token="<unk>")
    image_processor = BlipImageProcessor(size={"height": image_size, "width": image_size})

    image_token_index = None
    if not legacy:  # the processor adds <image> to the tokenizer; legacy: the loader must add it (and grow the embeddings)
        processor = Blip2Processor(image_processor=image_processor, tokenizer=tokenizer, num_query_tokens=num_query_tokens)
        image_token_index = tokenizer.convert_tokens_to_ids(IMAGE_TOKEN)
    text_vocab = len(tokenizer)

    heads = 2
    config = Blip2Config(
        vision_config={
            "hidden_size": width, "intermediate_size": 2 * width, "num_hidden_layers": 1, "num_attention_heads": heads,
            "image_size": image_size, "patch_size": image_size // 4,
        },
        qformer_config={
            "hidden_size": width, "intermediate_size": 2 * width, "num_hidden_layers": 1, "num_attention_heads": heads,
            "encoder_hidden_size": width, "vocab_size": 8, "cross_attention_frequency": 1,
        },
        text_config={
            "model_type": "opt", "vocab_size": text_vocab, "hidden_size": width, "ffn_dim": 2 * width,
            "num_hidden_layers": 1, "num_attention_heads": heads, "max_position_embeddings": 128,
            "word_embed_proj_dim": width, "bos_token_id": eos_id, "eos_token_id": eos_id, "pad_token_id": pad_id,
        },
        num_query_tokens=num_query_tokens,
        image_token_index=image_token_index,
    )
    torch.manual_seed(seed)
    model = Blip2ForConditionalGeneration(config).eval()
    with torch.no_grad():
        # Special tokens get all-zero output rows (logit 0, below the best of ~50 random word logits), so
        # the random decoder writes words until max_new_tokens instead of <unk>s or an immediate </s>
        # (an empty caption): captions are then non-empty with the checkpoint's default settings.
        language = model.language_model
        special = [vocab[t] for t in SPECIALS] + ([image_token_index] if image_token_index is not None else [])
        for matrix in {id(m): m for m in (language.get_input_embeddings().weight, language.get_output_embeddings().weight)}.values():
            matrix[special] = 0.0
    model.save_pretrained(out)
    if legacy:
        tokenizer.save_pretrained(out)
        image_processor.save_pretrained(out)
    else:
        processor.save_pretrained(out)
    return out
