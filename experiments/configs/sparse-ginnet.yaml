# Sparse-GINNet: rectangle-metric accuracy (%) for each kept fraction K and train-test split.
title: "Sparse-GINNet: accuracy (%) by K and train-test split"
layout: k_by_split
dataset: cornell
models:
  - {model: sparse-ginnet, k: [0.1, 0.3, 0.5, 0.7, 0.9]}
splits: [0.1, 0.3, 0.5, 0.7, 0.9]
notes: "Paper (Cornell, 90-10): 97.75 % at K = 50 % (296,150 parameters); K = 90 % collapses (~63 %)."
