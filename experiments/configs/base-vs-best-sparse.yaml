# Base models vs their best sparse version (best accuracy over K), 90-10 split.
title: "Base vs best sparse model, 90-10 split"
layout: base_vs_best
dataset: cornell
models:
  - {model: grconvnet}
  - {model: sparse-grconvnet, k: [0.1, 0.3, 0.5, 0.7, 0.9]}
  - {model: ginnet}
  - {model: sparse-ginnet, k: [0.1, 0.3, 0.5, 0.7, 0.9]}
splits: [0.9]
notes: "Paper (Cornell, 90-10): GR-ConvNet 97.75 % (1,900,900); Sparse-GRConvNet 97.75 % at K = 10 %; GI-NNet 98.87 % (592,300); Sparse-GINNet 97.75 % at K = 50 %."
