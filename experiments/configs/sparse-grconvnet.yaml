# Sparse-GRConvNet: rectangle-metric accuracy (%) for each kept fraction K and train-test split.
title: "Sparse-GRConvNet: accuracy (%) by K and train-test split"
layout: k_by_split
dataset: cornell
models:
  - {model: sparse-grconvnet, k: [0.1, 0.3, 0.5, 0.7, 0.9]}
splits: [0.1, 0.3, 0.5, 0.7, 0.9]
notes: "Paper (Cornell, 90-10): 97.75 % at K = 10 % (190,090 parameters); K = 90 % collapses (~63 %)."
