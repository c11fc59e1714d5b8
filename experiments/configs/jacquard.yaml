# The Jacquard table: both sparse models for each K, 90-10 split, on Jacquard.
title: "Jacquard: parameters and accuracy (%) by K, 90-10 split"
layout: k_by_model
dataset: jacquard
models:
  - {model: sparse-grconvnet, k: [0.1, 0.3, 0.5, 0.7, 0.9]}
  - {model: sparse-ginnet, k: [0.1, 0.3, 0.5, 0.7, 0.9]}
splits: [0.9]
notes: "Paper (Jacquard): Sparse-GRConvNet 85.77 % at K = 30 %, Sparse-GINNet 81.11 % at K = 10 %; K = 90 % collapses (~40-45 %)."
