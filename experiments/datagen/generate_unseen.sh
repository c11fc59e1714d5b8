#!/usr/bin/env bash
# The data of unfamiliar objects (not committed; written to DATA_ROOT/unseen, DATA_ROOT defaulting
# to data/ in the repository): 6,000 training scenes of today's mount with the twin's default
# physics (its Baxter profile, twin.fidelity), drawn from the `varied` pool (random_urdfs 0-799,
# primitives and the procedural shapes of twin.shapes, 0-7999), isolated, packed, pile and with
# distractors, the camera jittered around the design mount; beside them an object-wise validation
# set (`varied_validation`: random_urdfs 800-899 and shapes 8000-8999) and an image-wise test set
# (new scenes of the training objects).  Held out, never generated: random_urdfs 900-999, shapes
# 9000-9999.  One generation run per folder, all read as one twin dataset; the folders come in
# the order a stopped run is most useful in (the first isolated scenes, the validation set,
# clutter, the two test sets, then distractors and more isolated scenes; each folder has its own
# seed, so the order changes no scene).  Resumable: run it again after an interruption, and each folder
# continues where it stopped.  Train on DATA_ROOT/unseen/train (every folder in it: one twin
# dataset); score object-wise on unseen/validation (and validation_pile), image-wise on unseen/heldout.
set -euo pipefail
cd "$(dirname "$0")/../.."
W=${WORKERS:-2}
D=${OUT:-${DATA_ROOT:-data}/unseen}
G="python -m twin.datagen --workers $W --no-progress --fidelity baxter"
J="--camera-jitter 0.02 --camera-rotation-jitter 2"
JD="--camera-jitter 0.03 --camera-rotation-jitter 3"
$G --objects varied --scenes 2000 --out "$D/train/isolated" --seed 50 $J
$G --objects varied_validation --scenes 300 --out "$D/validation" --seed 51 $J
$G --objects varied --scenes 600 --out "$D/train/packed" --seed 52 --scene packed --antipodal 8 --random 2 $J
$G --objects varied --scenes 600 --out "$D/train/pile" --seed 53 --scene pile --antipodal 8 --random 2 $J
$G --objects varied --scenes 300 --out "$D/heldout" --seed 58 $J
$G --objects varied_validation --scenes 150 --out "$D/validation_pile" --seed 59 --scene pile --antipodal 8 --random 2 $J
$G --objects varied --scenes 1200 --out "$D/train/isolated_distractors" --seed 54 --distractors $JD
$G --objects varied --scenes 300 --out "$D/train/packed_distractors" --seed 55 --scene packed --antipodal 8 --random 2 --distractors $JD
$G --objects varied --scenes 300 --out "$D/train/pile_distractors" --seed 56 --scene pile --antipodal 8 --random 2 --distractors $JD
$G --objects varied --scenes 1000 --out "$D/train/isolated_more" --seed 57 $J
