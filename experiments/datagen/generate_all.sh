#!/usr/bin/env bash
# The twin's grasp datasets (not committed; written to /work/data).  Resumable: run it again after
# an interruption and finished scenes are skipped.  Log: /work/data/datagen.log
set -euo pipefail
cd "$(dirname "$0")/../.."
W=${WORKERS:-2}
# 1. A first slice of the training set (throughput and label check early).
python -m twin.datagen --objects train --scenes 600 --out /work/data/twin_train --workers "$W" --seed 0 --no-progress
# 2. Validation objects (random_urdfs 800-899), for object-wise evaluation.
python -m twin.datagen --objects validation --scenes 200 --out /work/data/twin_val --workers "$W" --seed 1 --no-progress
# 3. Extend the training set (same folder and seed: scenes 0-599 are kept).
python -m twin.datagen --objects train --scenes "${TRAIN_SCENES:-2400}" --out /work/data/twin_train --workers "$W" --seed 0 --no-progress
