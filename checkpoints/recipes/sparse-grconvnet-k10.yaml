# The last step of checkpoints/sparse-grconvnet-k10.pt (the default): the isolated weights
# fine-tuned on isolated, cluttered and distractor scenes of today's mount.
#   python -m twin.train --recipe checkpoints/recipes/sparse-grconvnet-k10.yaml --data-root DATA_ROOT
# Data: experiments/datagen/generate_finetune.sh, every folder of DATA_ROOT/mix (the run that made
# the shipped file read them as /work/data/mix2); 1,045 training images.  8 x 150 steps of 8.
# The run's last.pt, written compact, is the shipped file (checkpoints/README.md).
description: Sparse-GRConvNet K = 10 %, fine-tuned for clutter and distractors (the default)
ships_as: checkpoints/sparse-grconvnet-k10.pt
model: sparse-grconvnet
k: 0.1
init: checkpoints/sparse-grconvnet-k10-isolated.pt
dataset: twin
data: mix
split: 0.92
seed: 0
steps: 1200
batches_per_epoch: 150
batch_size: 8
val_batches: 8
schedule: cosine
lr: 1.0e-4
loss_weights: [1, 1, 1, 4]
augment: true
train_crop: 112
cache_samples: true
