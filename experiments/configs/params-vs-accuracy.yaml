# Parameters vs accuracy for each K, both sparse models, on the 90-10 split.
title: "Parameters vs accuracy (%) by K, 90-10 split"
layout: k_by_model
dataset: cornell
models:
  - {model: sparse-grconvnet, k: [0.1, 0.3, 0.5, 0.7, 0.9]}
  - {model: sparse-ginnet, k: [0.1, 0.3, 0.5, 0.7, 0.9]}
splits: [0.9]
notes: "The paper's parameter column is K x the base count (GR-ConvNet 1,900,900; GI-NNet 592,300)."
