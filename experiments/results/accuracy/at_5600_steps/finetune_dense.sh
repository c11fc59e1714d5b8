#!/bin/bash
# Fine-tune the three 4,600-step runs on the densified twin data: 5 epochs x 200 batches = 1,000
# steps, Adam 5e-4 with a fresh cosine schedule, otherwise the settings of the original runs.
# Run after experiments/datagen/generate_all.sh (step 4, the densified data).
# Rerunning resumes (a run folder with last.pt continues with --resume instead of --init).
# Data under DATA_ROOT (default data/ in the repository, git-ignored), runs under RUNS (default runs/).
cd "$(dirname "$0")/../../../.."
PY=${PYTHON:-python}
D=${DATA_ROOT:-data}
R=${RUNS:-runs}
COMMON="--dataset twin --path $D/twin_train_dense --split 0.9 --epochs 5 --batch-size 8 --lr 5e-4 --schedule cosine --batches-per-epoch 200 --val-batches 8 --workers 0 --augment --seed 0"
O=$R/dense
L=$R/long
mkdir -p "$O"
go() {  # name model-args
  local name=$1; shift
  local start="--init $L/$name/last.pt"
  [ -f $O/$name/last.pt ] && start="--resume"
  ( OMP_NUM_THREADS=1 $PY -m twin.train "$@" $COMMON --out $O/$name $start && touch $O/$name/done ) > $O/$name.log 2>&1 &
}
echo "start $(date)"
go sgr_k10 --model sparse-grconvnet --k 0.1
go sgi_k50 --model sparse-ginnet --k 0.5
go gr_dense --model grconvnet
wait
echo "done $(date)"
