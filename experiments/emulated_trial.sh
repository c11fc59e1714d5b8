#!/usr/bin/env bash
# The trial over the wire, unattended: a ROS master, the twin emulating Baxter
# (python -m twin.emulate), the real-robot driver with configs/emulated.yaml and the emulator as
# the operator (twin.trial --operator emulator); then the twin run directly on the same
# placements (the same --seed: attempt T of each object is placed where the direct trial's is).
#   experiments/emulated_trial.sh            # OUT=trial_emulated SEED=31 PORT=11411 TRIALS=3
# Writes OUT/emulated/report.json and OUT/direct/report.json; resumable (--resume).
set -u
cd "$(dirname "$0")/.."
OUT=${OUT:-trial_emulated}; SEED=${SEED:-31}; PORT=${PORT:-11411}; TRIALS=${TRIALS:-3}
mkdir -p "$OUT"
export ROS_MASTER_URI=http://127.0.0.1:$PORT ROS_HOME=${ROS_HOME:-$OUT/ros_home}
roscore -p "$PORT" > "$OUT/roscore.log" 2>&1 &
CORE=$!
sleep 4
python -m twin.emulate --objects set1 --seed "$SEED" < /dev/null > "$OUT/emulate.log" 2>&1 &
EMU=$!
# the emulator's camera renders its first frame in seconds on an idle machine, longer on a busy one
for _ in $(seq 120); do timeout 5 rostopic echo -n1 /camera/color/camera_info > /dev/null 2>&1 && break; sleep 1; done
python -m twin.trial --config configs/emulated.yaml --objects set1 --operator emulator --trials-per-object "$TRIALS" \
  --seed "$SEED" --out "$OUT/emulated" --no-overlays --resume
rc=$?
kill $EMU; sleep 2; kill -9 $EMU 2>/dev/null
kill $CORE; sleep 1; pkill -f "rosmaster.*-p $PORT" 2>/dev/null
python -m twin.trial --objects set1 --trials-per-object "$TRIALS" --seed "$SEED" --out "$OUT/direct" --no-overlays --resume
exit $rc
