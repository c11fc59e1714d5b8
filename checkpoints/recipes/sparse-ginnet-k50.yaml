# The last step of checkpoints/sparse-ginnet-k50.pt: the isolated weights fine-tuned on isolated
# and cluttered scenes of today's mount, then batch norm recomputed on whole frames
# (experiments/bn_reestimate.py; checkpoints/README.md).
#   python -m twin.train --recipe checkpoints/recipes/sparse-ginnet-k50.yaml --data-root DATA_ROOT
# Data: DATA_ROOT/mix_ginnet of experiments/datagen/generate_finetune.sh (630 images with grasps;
# the run that made the shipped file read /work/data/mix).  8 x 120 steps of 8.
description: Sparse-GINNet K = 50 %, fine-tuned for clutter
ships_as: checkpoints/sparse-ginnet-k50.pt
model: sparse-ginnet
k: 0.5
init: checkpoints/sparse-ginnet-k50-isolated.pt
dataset: twin
data: mix_ginnet
split: 0.92
seed: 0
steps: 960
batches_per_epoch: 120
batch_size: 8
val_batches: 8
schedule: cosine
lr: 3.0e-5
warmup_steps: 100
loss_weights: [1, 1, 1, 4]
augment: true
train_crop: 112
cache_samples: true
