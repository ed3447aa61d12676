"""The numeric pre-split: where a whitespace-delimited piece may be cut into tokens.

The paper's ``utils/tokenizer.py`` trains sentencepiece with its defaults, whose only rule here is
``split_by_unicode_script``: letters (Latin) never share a token with digits or punctuation (both
script "Common"). Digits and brackets/commas do share: its BPE learns pieces such as ``▁(-0.18,``
and ``),``-suffixed numbers. Our numeric tokenizer adds one rule, applied at training time through
sentencepiece's ``pretokenization_delimiter``: a number ``-?D+(.D+)?`` is its own pre-token, so no
learned piece joins a number's characters (sign, integer part, decimal point, decimal part) with
anything but other characters of the same number (and the leading ``▁``). Encoding needs no rule:
the merges that would cross a boundary were never learned.
"""

from __future__ import annotations

import re

# Training-time boundary mark; a private-use character the corpus never contains (checked).
DELIMITER = "\ue000"
NUMBER = re.compile(r"-?[0-9]+(?:\.[0-9]+)?")
WORD_BOUNDARY = "\u2581"  # sentencepiece's whitespace mark
_NUMBER_CHARS = frozenset("0123456789.-")
_DIGITS = frozenset("0123456789")


def split_numbers(piece: str) -> list[str]:
    """``piece`` cut before and after every number.

    >>> split_numbers("[(-0.18,")
    ['[(', '-0.18', ',']
    >>> split_numbers("frames.")
    ['frames.']
    """
    parts: list[str] = []
    last = 0
    for match in NUMBER.finditer(piece):
        if match.start() > last:
            parts.append(piece[last:match.start()])
        parts.append(match.group())
        last = match.end()
    if last < len(piece):
        parts.append(piece[last:])
    return parts


def mark_boundaries(piece: str) -> str:
    """``piece`` with :data:`DELIMITER` at each pre-token boundary (what sentencepiece trains on)."""
    if DELIMITER in piece:
        raise ValueError(f"piece {piece!r} contains the reserved character U+E000")
    return DELIMITER.join(split_numbers(piece))


def mixes_letters_and_digits(token: str) -> bool:
    """The paper's "mixed" vocabulary entry: a letter and a digit in one token."""
    return any(c in _DIGITS for c in token) and any(c.isalpha() for c in token)


def mixes_number_and_other(token: str) -> bool:
    """A digit together with anything that is not part of a number (letters, brackets, commas, …);
    the leading ``▁`` does not count."""
    body = token.lstrip(WORD_BOUNDARY)
    return any(c in _DIGITS for c in body) and any(c not in _NUMBER_CHARS for c in body)
