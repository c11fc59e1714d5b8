#!/bin/bash
# The clutter fine-tuning of the shipped default (checkpoints/sparse-grconvnet-k10.pt, the
# "fourth fine-tuning" of checkpoints/README.md).  From the isolated-scene weights before it
# (checkpoints/sparse-grconvnet-k10-isolated.pt), on the mixed data of
# experiments/datagen/generate_finetune.sh (cluttered packed and pile scenes, isolated scenes plain
# and with distractors; every folder of it): 8 epochs x 150 batches = 1,200 steps of 8 native-scale
# 112 x 112 windows (--train-crop), Adam 1e-4 with a fresh cosine schedule, the width loss
# weighted 4 (as the second fine-tuning), augmentation, bf16 where the CPU has it, seed 0, a
# 92 / 8 image split of the mixed data; the final epoch's last.pt is the shipped one (the
# epochs' held-out scores were one image apart).  Rerunning resumes a run that has a last.pt.
# Sparse-GINNet (sgi_k50, the shipped sparse-ginnet-k50.pt) differs: from its isolated weights
# (sparse-ginnet-k50-isolated.pt), on generate_finetune.sh's mix_ginnet, Adam 3e-5 after 100
# warm-up steps, 8 x 120 steps, and the batch-norm statistics recomputed over 32 batches of whole
# training inputs after each epoch (--bn-recalibrate, the default with --train-crop): with the
# windows' statistics its accuracy on whole images halved.
# Names (sgr_k10, sgi_k50, gr_dense) pick the runs.  gr_dense is the dense baseline: GR-ConvNet
# holding the isolated weights' kept weights (folded, every weight free: python -m twin.nets
# --fold), fine-tuned with the same recipe.
set -euo pipefail
cd "$(dirname "$0")/../../.."
O=${OUT:-${RUNS:-runs}/clutter_ft}
DATA=${DATA:-${DATA_ROOT:-data}/mix}
DATA_GINNET=${DATA_GINNET:-${DATA_ROOT:-data}/mix_ginnet}
COMMON="--dataset twin --path $DATA --split 0.92 --epochs 8 --batch-size 8 --schedule cosine --batches-per-epoch 150
        --val-batches 8 --workers 0 --augment --seed 0 --train-crop 112 --cache-samples --lr 1e-4 --loss-weights 1,1,1,4"
mkdir -p "$O"
go() {  # name start-checkpoint model-args
  local name=$1 init=$2; shift 2
  local start="--init $init"
  [ -f "$O/$name/last.pt" ] && start="--resume"
  python -m twin.train $COMMON "$@" --out "$O/$name" $start
}
for name in ${*:-sgr_k10}; do
  case $name in
    # The shipped default was made before --bn-recalibrate: 0 keeps the steps' statistics.
    sgr_k10) go sgr_k10 checkpoints/sparse-grconvnet-k10-isolated.pt --model sparse-grconvnet --k 0.1 --bn-recalibrate 0 ;;
    sgi_k50) go sgi_k50 checkpoints/sparse-ginnet-k50-isolated.pt --model sparse-ginnet --k 0.5 \
               --path "$DATA_GINNET" --lr 3e-5 --warmup-steps 100 --batches-per-epoch 120 --bn-recalibrate 32 ;;
    gr_dense)
      [ -f "$O/grconvnet-folded.pt" ] || python -m twin.nets --fold checkpoints/sparse-grconvnet-k10-isolated.pt --out "$O/grconvnet-folded.pt"
      go gr_dense "$O/grconvnet-folded.pt" --model grconvnet --bn-recalibrate 0 ;;
    *) echo "unknown run $name (sgr_k10, sgi_k50, gr_dense)" >&2; exit 2 ;;
  esac
done
