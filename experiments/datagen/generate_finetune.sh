#!/usr/bin/env bash
# The fine-tuning data of the shipped checkpoints' clutter and distractor round (not committed;
# written to DATA_ROOT/mix, DATA_ROOT defaulting to data/ in the repository, one generation run per folder, all read as one twin dataset):
# cluttered scenes (packed and pile, 5 objects, some with distractors) and isolated scenes (plain,
# and with distractors and a wider camera jitter), and Sparse-GINNet's subset of them (below).  The third fine-tuning (removed) read
# every folder but isolated_more; the fourth (the shipped default: checkpoints/README.md) all of them.  Resumable: run it again after an interruption.
# The held-out sets it is scored on are steps 2, 4 and 5 of generate_all.sh.
set -euo pipefail
cd "$(dirname "$0")/../.."
W=${WORKERS:-2}
D=${OUT:-${DATA_ROOT:-data}/mix}
G="python -m twin.datagen --objects train --workers $W --no-progress"
$G --scenes 100 --out "$D/packed" --seed 30 --scene packed --antipodal 8 --random 2
$G --scenes 100 --out "$D/pile" --seed 31 --scene pile --antipodal 8 --random 2
$G --scenes 300 --out "$D/isolated_distractors" --seed 32 --distractors --camera-jitter 0.03 --camera-rotation-jitter 3 --antipodal 40 --random 10
$G --scenes 40 --out "$D/packed_distractors" --seed 33 --scene packed --antipodal 8 --random 2 --distractors --camera-jitter 0.02 --camera-rotation-jitter 2
$G --scenes 40 --out "$D/pile_distractors" --seed 34 --scene pile --antipodal 8 --random 2 --distractors --camera-jitter 0.02 --camera-rotation-jitter 2
$G --scenes 150 --out "$D/isolated" --seed 35 --antipodal 40 --random 10
# More plain isolated scenes of today's mount (the fourth fine-tuning, so that isolated grasps keep
# their weight beside the clutter; the run that made them stopped at 439 scenes, 424 with grasps).
$G --scenes 439 --out "$D/isolated_more" --seed 40 --antipodal 40 --random 10
# Sparse-GINNet's fine-tuning data (DATA_ROOT/mix_ginnet): the plain packed, pile and isolated
# folders as generated (hard links made before the densify pass below, which replaces the grasp
# files of mix/ and so leaves these as they are) and the first 300 scenes of isolated_more; no
# distractor scenes.  630 images with grasps.
DG=${OUT_GINNET:-${DATA_ROOT:-data}/mix_ginnet}
mkdir -p "$DG"
for f in packed pile isolated; do
  if [ ! -e "$DG/$f" ]; then
    if [ -e "$D/$f/densify.json" ]; then
      echo "$D/$f is densified already: $DG needs its labels as generated (start from an empty $D)" >&2; exit 2
    fi
    cp -al "$D/$f" "$DG/$f"
  fi
done
$G --scenes 300 --out "$DG/isolated_more" --seed 40 --antipodal 40 --random 10
# Denser labels on the plain cluttered scenes (the densify pass rebuilds a scene without its
# distractors, so the scenes with them keep the generator's labels).
python -m twin.datagen.densify --data "$D/packed" --workers "$W" --seed 0 --no-progress
python -m twin.datagen.densify --data "$D/pile" --workers "$W" --seed 0 --no-progress
