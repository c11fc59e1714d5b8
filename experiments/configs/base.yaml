# Locked base config of the paper's tables (experiments/run.py).
# Every table config in this folder is built from this file. A table config may set only the
# table keys (title, layout, dataset, models, splits, notes); setting any key below is refused
# with an error naming the table file and the key, so every table shares one protocol.

# The paper's training and evaluation protocol (its section on experiments).
protocol:
  batch_size: 8            # images per step
  optimizer: adam
  lr: 0.001
  schedule: constant       # the paper states Adam at 1e-3 and no learning-rate schedule
  seed: 0                  # seeds the split, the initial weights/scores, order and augmentation
  object_wise: false       # image-wise train-test splits, as the paper's tables
  input_size: 224          # network input side in pixels (RGB-D, 4 channels)
  top_n: 1                 # top-1 grasp per image
  iou_threshold: 0.25      # rectangle metric: IoU > 25 %
  angle_threshold_deg: 30  # ... and orientation within 30 degrees
  # The model scored in eval.json: 'last' (after the final epoch). The train-test splits have no
  # separate validation side, so best.pt (best accuracy on the test side) would be chosen on the
  # very images it is scored on.
  checkpoint: last

# Scales: how much of the protocol is run. Epochs are per base architecture (the sparse models
# train as long as their family: Sparse-GRConvNet 50, Sparse-GINNet 30 in the paper).
scales:
  paper:                   # the paper's protocol exactly: every batch of every epoch
    epochs: {grconvnet: 50, ginnet: 30}
    batches_per_epoch: null      # one pass over the training side
    val_batches: null            # score the whole test side
    input_size: 224
  reduced:                 # sized for a 2-core CPU: ~6 min per cell (see experiments/README.md)
    epochs: {grconvnet: 5, ginnet: 5}
    batches_per_epoch: 50        # 250 steps of 8 images per cell
    val_batches: 4               # per-epoch progress check on 32 test images; the cell's score
                                 # (eval.json) is always on the whole test side
    input_size: 224
  smoke:                   # plumbing check: seconds per cell, accuracies mean nothing
    epochs: {grconvnet: 1, ginnet: 1}
    batches_per_epoch: 2
    val_batches: 1
    input_size: 64
    synthetic_images: 12   # size of the generated fixture when --dataset synthetic
