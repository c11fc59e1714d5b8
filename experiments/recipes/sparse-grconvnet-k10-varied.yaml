# A candidate for the default (not shipped yet): the default's weights fine-tuned on the training
# scenes of the varied pool (every folder of unseen/train: isolated, packed, pile, distractors) (random shapes, primitives and twin.shapes' procedural objects,
# ids 0-7999; held out: shapes 9000-9999 and random_urdfs 900-999), Baxter fidelity, camera
# jittered around today's mount.
#   python -m twin.train --recipe experiments/recipes/sparse-grconvnet-k10-varied.yaml --data-root DATA_ROOT
# Data: experiments/datagen/generate_unseen.sh, DATA_ROOT/unseen/train (the images there when the
# run starts; its split.json keeps them, so folders written later join a new run only).
# A first run at Adam 3e-4 on the isolated folder alone did not move: train loss 0.0197 -> 0.0199
# and 67.2 % -> 67.2 % of its 64 held-out images over 1,050 steps; this one takes Adam 1e-3 after
# 100 warm-up steps.
# Scored one pass (no test-time averaging) on DATA_ROOT/unseen/validation (object-wise: pool
# varied_validation) and unseen/heldout (image-wise).  Resumable: run the same command again.
description: Sparse-GRConvNet K = 10 %, fine-tuned on the varied pool's training scenes
model: sparse-grconvnet
k: 0.1
init: checkpoints/sparse-grconvnet-k10.pt
dataset: twin
data: unseen/train
split: 0.95
seed: 0
steps: 6000
batches_per_epoch: 150
batch_size: 8
val_batches: 8
schedule: cosine
lr: 1.0e-3
warmup_steps: 100
loss_weights: [1, 1, 1, 4]
augment: true
train_crop: 112
cache_samples: true
threads: 1
