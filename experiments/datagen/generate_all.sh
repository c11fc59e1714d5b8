#!/usr/bin/env bash
# The twin's grasp datasets (not committed; written to DATA_ROOT, default data/ in the
# repository, which git ignores).  Resumable: run it again after
# an interruption and finished scenes are skipped.  Log: DATA_ROOT/datagen.log
set -euo pipefail
cd "$(dirname "$0")/../.."
W=${WORKERS:-2}
D=${DATA_ROOT:-data}
# 1. A first slice of the training set (throughput and label check early).
python -m twin.datagen --objects train --scenes 600 --out $D/twin_train --workers "$W" --seed 0 --no-progress
# 2. Validation objects (random_urdfs 800-899), for object-wise evaluation.
python -m twin.datagen --objects validation --scenes 200 --out $D/twin_val --workers "$W" --seed 1 --no-progress
# 3. Extend the training set (same folder and seed: scenes 0-599 are kept).
python -m twin.datagen --objects train --scenes "${TRAIN_SCENES:-2400}" --out $D/twin_train --workers "$W" --seed 0 --no-progress
# 4. Denser labels (Jacquard-like, about 45 grasps per scene): 60 more candidates tried on every
#    written scene of hard-linked copies (the originals stay as they are; a densify pass replaces
#    the grasp files, it never writes into them).  Resumable in the same way.
[ -e $D/twin_train_dense ] || cp -al $D/twin_train $D/twin_train_dense
[ -e $D/twin_val_dense ] || cp -al $D/twin_val $D/twin_val_dense
python -m twin.datagen.densify --data $D/twin_val_dense --workers "$W" --seed 0 --no-progress
python -m twin.datagen.densify --data $D/twin_train_dense --workers "$W" --seed 0 --no-progress
# 5. A second image-wise test set that no checkpoint has trained on: new scenes (seed 2) of the
#    training objects, densified like the others.  It does not depend on the training split, so
#    it stays valid when the data is regenerated on another machine.
python -m twin.datagen --objects train --scenes 250 --out $D/twin_heldout --workers "$W" --seed 2 --no-progress
[ -e $D/twin_heldout_dense ] || cp -al $D/twin_heldout $D/twin_heldout_dense
python -m twin.datagen.densify --data $D/twin_heldout_dense --workers "$W" --seed 0 --no-progress
# 6. A selection set for choosing inference settings (decoding, input size, test-time
#    averaging) without looking at either test set: new scenes (seed 3) of the training objects.
python -m twin.datagen --objects train --scenes 150 --out $D/twin_select --workers "$W" --seed 3 --no-progress
[ -e $D/twin_select_dense ] || cp -al $D/twin_select $D/twin_select_dense
python -m twin.datagen.densify --data $D/twin_select_dense --workers "$W" --seed 0 --no-progress
