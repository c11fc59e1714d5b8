#!/bin/bash
# Second, longer fine-tuning on the densified twin data, from the end of at_5600_steps/finetune_dense.sh:
# 12 epochs x 200 batches = 2,400 steps with a fresh cosine schedule, otherwise the settings of
# the first fine-tuning (bf16, augmentation, seed 0, the same 90/10 image split).
#   dense GR-ConvNet: Adam 4e-4, loss weights 1,1,1,1 (as before);
#   the sparse models: Adam 2e-4 and the width map's loss weighted 4 (--loss-weights 1,1,1,4).
# Run with model names (sgr_k10 sgi_k50 gr_dense) to start only those; rerunning resumes (a run
# folder with last.pt continues with --resume instead of --init).
# Data under DATA_ROOT (default data/ in the repository, git-ignored), runs under RUNS (default runs/).
cd "$(dirname "$0")/../../.."
PY=${PYTHON:-python}
D=${DATA_ROOT:-data}
R=${RUNS:-runs}
COMMON="--dataset twin --path $D/twin_train_dense --split 0.9 --epochs 12 --batch-size 8 --schedule cosine --batches-per-epoch 200 --val-batches 8 --workers 0 --augment --seed 0"
SPARSE="--lr 2e-4 --loss-weights 1,1,1,4"
O=$R/dense2
I=$R/dense
mkdir -p $O
go() {  # name model-args
  local name=$1; shift
  [ -n "$ONLY" ] && [[ " $ONLY " != *" $name "* ]] && return
  local start="--init $I/$name/last.pt"
  [ -f $O/$name/last.pt ] && start="--resume"
  ( OMP_NUM_THREADS=1 $PY -m twin.train "$@" $COMMON --out $O/$name $start && touch $O/$name/done ) > $O/$name.log 2>&1 &
}
ONLY="$*"
echo "start $(date)"
go sgr_k10 --model sparse-grconvnet --k 0.1 $SPARSE
go sgi_k50 --model sparse-ginnet --k 0.5 $SPARSE
go gr_dense --model grconvnet --lr 4e-4
wait
echo "done $(date)"
