"""The LMTraj numeric tokenizer: count the corpus once, train sentencepiece, write a Hugging Face dir.

- :mod:`~trajprep.tokenizer.options`: model types and training options (no heavy imports);
- :mod:`~trajprep.tokenizer.corpus`: corpus file names, readers (json and a fast positional path);
- :mod:`~trajprep.tokenizer.counting`: exact piece frequencies in one parallel streaming pass;
- :mod:`~trajprep.tokenizer.pretokenize`: the numeric pre-split rule and the "mixed" tests;
- :mod:`~trajprep.tokenizer.train`: sentencepiece training from the frequencies, output directories;
- :mod:`~trajprep.tokenizer.hf`: ``tokenizer.json`` and friends, equivalent to the sentencepiece model;
- :mod:`~trajprep.tokenizer.report`: the paper's comparison table.
"""

from trajprep.tokenizer.options import MODEL_TYPES, REPORT_FILE, TrainOptions

__all__ = ["MODEL_TYPES", "REPORT_FILE", "TrainOptions"]
