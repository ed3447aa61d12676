"""The LMTraj question-answering corpus: records, the byte assembler and the streaming exporter.

- :mod:`trajprep.corpus.variants` — the eight file variants and their names;
- :mod:`trajprep.corpus.inputs` — a fold/phase's windows, prompt sets, scenes and coordinates;
- :mod:`trajprep.corpus.augment` — pixel conversion, flip centres, the 200 train augmentations;
- :mod:`trajprep.corpus.reference` — the records as Python objects, step by step (the slow oracle);
- :mod:`trajprep.corpus.numfmt`, :mod:`~trajprep.corpus.assemble`, :mod:`~trajprep.corpus.kernel` —
  the same bytes without record objects (vectorised formatting, piece pools, one compiled loop);
- :mod:`trajprep.corpus.writer` — chunks, worker processes, atomic hashed/compressed files;
- :mod:`trajprep.corpus.layout` — the record's fields, described once (walked by assembler and reference);
- :mod:`trajprep.corpus.chat` — the chat form of a record (``export --format messages`` / ``prompt-completion``);
- :mod:`trajprep.corpus.export` — folds x phases x variants, manifest, resume, dataset card;
- :mod:`trajprep.corpus.shards`, :mod:`~trajprep.corpus.parquet` — shard cuts and names, typed parquet files;
- :mod:`trajprep.corpus.cluster` — the same export as one task per shard on a Dask cluster (``--engine dask``);
- :mod:`trajprep.corpus.stream`, :mod:`~trajprep.corpus.iterable` — the records generated on the fly,
  whole or per shard, and Hugging Face / torch datasets over them.

See ``docs/export.md`` (its section "The chat corpus" for the chat forms), ``docs/streaming.md`` and ``docs/llm-finetuning.md``.
"""
