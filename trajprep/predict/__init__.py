"""``trajprep predict``: a corpus's test records through any OpenAI-compatible server, answers kept.

corpus (JSON or chat form) -> requests (the chat form with the training system prompt, or the
paper's T5 prompt for a completions endpoint) -> ``--samples`` answers per record -> a predictions
file that ``trajprep eval predictions`` scores (best of N, per fold and AVG, beside the baselines).

- :mod:`~trajprep.predict.inputs`: which corpus file a selection (fold, phase, variant) is, and each
  record's request, built the way the corpus was trained;
- :mod:`~trajprep.predict.run`: the output folder, the durable predictions file and the loop over
  the records (trajprep's one server client, :mod:`trajprep.zero.client`);
- :mod:`~trajprep.predict.score`: a predict folder scored per fold and averaged, beside stop, linear
  and Kalman on the same records.
"""
