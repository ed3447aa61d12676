"""A tiny chat model for the TRL tests: trajprep's own tokenizer with chat turns, and a 2-layer Llama.

The tokenizer is trained by trajprep (:func:`trajprep.tokenizer.counting.count_pieces` and
:func:`trajprep.tokenizer.train.train_sentencepiece`, the passes of ``trajprep tokenizer train``) on a
JSON corpus file, and turned into a decoder's tokenizer by :func:`trajprep.tokenizer.hf.tokenizer_files`'s
``tokenizer.json`` with three changes a chat model needs: no ``</s>`` appended to every text (the T5
post-processor; a decoder's template places its own end-of-turn), the chat turn markers
``<|im_start|>`` / ``<|im_end|>`` as special tokens (``<|im_end|>`` its eos) and ``"\\n"`` as an added
token (sentencepiece's normalizer would fold it into a space or ``<unk>``; the template's lines need
it). The chat template is SmolLM2's as TRL ships it (``trl/chat_templates/smollm2.jinja``, read from
the installed package), so ``assistant_only_loss`` swaps in TRL's own training template for it, as for
a real SmolLM2 checkpoint. No hub access.
"""

from __future__ import annotations

from pathlib import Path

import torch


def chat_template() -> str:
    """SmolLM2's chat template, from the installed TRL."""
    import trl

    return (Path(trl.__file__).parent / "chat_templates" / "smollm2.jinja").read_text(encoding="utf-8")


def trajprep_chat_tokenizer(json_corpus_file: Path, vocab_size: int = 512):
    """trajprep's BPE tokenizer trained on the file's observation/forecast text, with chat turns."""
    from tokenizers import AddedToken
    from transformers import PreTrainedTokenizerFast

    from trajprep.tokenizer import hf
    from trajprep.tokenizer.counting import count_pieces
    from trajprep.tokenizer.options import TrainOptions
    from trajprep.tokenizer.train import train_sentencepiece

    counts = count_pieces([Path(json_corpus_file)], workers=1)
    proto = train_sentencepiece(counts.counts, "bpe", TrainOptions(vocab_size=vocab_size))
    tok, _files = hf.tokenizer_files(proto, "bpe", 0)
    tok.post_processor = None  # T5's "append </s>": a decoder's chat template ends its turns itself
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, unk_token=hf.UNK, pad_token=hf.PAD, eos_token="<|im_end|>")
    fast.add_special_tokens({"additional_special_tokens": ["<|im_start|>", "<|im_end|>"]})
    fast.add_tokens([AddedToken("\n", normalized=False, special=False)])
    fast.chat_template = chat_template()
    return fast


def save_tiny_llama(tokenizer, out: Path, seed: int = 0) -> Path:
    """A randomly initialised 2-layer Llama (hidden 32) over the tokenizer's vocabulary, saved with it."""
    from transformers import LlamaConfig, LlamaForCausalLM

    torch.manual_seed(seed)
    config = LlamaConfig(
        vocab_size=len(tokenizer), hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=4,
        num_key_value_heads=2, max_position_embeddings=2048, tie_word_embeddings=True,
        pad_token_id=tokenizer.pad_token_id, eos_token_id=tokenizer.eos_token_id, bos_token_id=None,
    )
    model = LlamaForCausalLM(config)
    model.generation_config.eos_token_id = tokenizer.eos_token_id
    model.generation_config.pad_token_id = tokenizer.pad_token_id
    out = Path(out)
    model.save_pretrained(out)
    tokenizer.save_pretrained(out)
    return out
