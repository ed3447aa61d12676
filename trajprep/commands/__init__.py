"""Click commands, one module each; registered in :mod:`trajprep.cli`."""
