"""The paper's caption post-processing (LMTrajectory ``model/imagemodel.py``): strip, end with a period.

>>> postprocess("  a group of people walking on a sidewalk \\n")
'a group of people walking on a sidewalk.'
>>> postprocess("a view of people walking on the snow covered ground.")
'a view of people walking on the snow covered ground.'
"""

from __future__ import annotations


def postprocess(text: str) -> str | None:
    """``text`` stripped and ending with ``.``; ``None`` for an empty caption (the paper's code crashed there)."""
    text = text.strip()
    if not text:
        return None
    return text if text.endswith(".") else text + "."
