#!/usr/bin/env bash
# The corrected pose against the raw encoders on held-out 30 Hz sequences of the default robot
# (room, Kinect model, encoder bias sigma 3 deg): per sequence, the median arm joint-angle error and
# wrist position error of the encoders, the joint-estimate correction (votes), the per-frame dense
# fit (dense) and the dense fit with the bias learned over the sequence (tracked, after 3 s), at the
# default pipeline's stride 2; then the per-joint table. Writes benches/results/precision.json.
#
#   bash benches/precision.sh                 # 8 sequences (seeds 101-108) of 300 frames
#   SEEDS="101 102" FRAMES=150 bash benches/precision.sh
#   # occluders: boxes and cylinders in front of the arms, an object in the left hand
#   OUT=/tmp/armpose-occluded EXTRA="--occluders 3 --held-object" SEEDS="101 102 103 104" \
#     RESULT=benches/results/precision_occluded.json bash benches/precision.sh
#   # the Panda with a fixed external camera whose recorded pose is 10 mm / 1 deg off
#   ROBOT=models/franka_panda/panda.urdf FOREST=/tmp/arm/panda.forest OUT=/tmp/armpose-panda \
#     EXTRA="--camera look-at:1.3,-0.5,0.9:0.1,0,0.35 --camera-pose-error 10,1" \
#     RESULT=benches/results/precision_panda.json bash benches/precision.sh
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-/tmp/armpose-precision}
FRAMES=${FRAMES:-300}
SEEDS=${SEEDS:-"101 102 103 104 105 106 107 108"}
EXTRA=${EXTRA:-}
ROBOT_ARGS=()
[ -n "${ROBOT:-}" ] && ROBOT_ARGS=(--robot "$ROBOT")
FOREST_ARGS=()
[ -n "${FOREST:-}" ] && FOREST_ARGS=(--forest "$FOREST")
cargo build --release -q -p armpose
mkdir -p "$OUT"
for s in $SEEDS; do
    if [ ! -f "$OUT/seq$s/manifest.json" ]; then
        target/release/armpose synth "${ROBOT_ARGS[@]}" --out "$OUT/seq$s" --frames "$FRAMES" \
            --fps 30 --seed "$s" --encoder-bias-deg 3 --overwrite $EXTRA
    fi
    target/release/armpose eval "${ROBOT_ARGS[@]}" "${FOREST_ARGS[@]}" --data "$OUT/seq$s" \
        --out "$OUT/eval$s" --overwrite --stride 2 --sequence \
        --overlays 0 | grep -E "^median"
done
python3 benches/precision_table.py "$OUT" $SEEDS
