# Base vs sparse models for each train-test split. The sparse models run at the K the paper
# reports as their best on Cornell 90-10 (Sparse-GRConvNet 10 %, Sparse-GINNet 50 %).
title: "Base vs sparse models: accuracy (%) by train-test split"
layout: model_by_split
dataset: cornell
models:
  - {model: grconvnet}
  - {model: sparse-grconvnet, k: [0.1]}
  - {model: ginnet}
  - {model: sparse-ginnet, k: [0.5]}
splits: [0.1, 0.3, 0.5, 0.7, 0.9]
