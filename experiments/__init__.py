"""Experiments: the paper's tables as configs (``experiments/configs``) and their runner
(``python -m experiments.run``), plus the data-generation and learning-curve probes."""
