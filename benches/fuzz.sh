#!/usr/bin/env bash
# Coverage-guided fuzzing of what armpose reads from outside: the URDF + description loader, the
# forest file, a dataset's manifest and frame index, the pipeline config (TOML), a ROS 2
# recording (MCAP) replayed, and the wire messages a stage reads (benches/fuzz/fuzz_targets/).
# cargo fuzz (libFuzzer) on stable Rust, without a sanitizer.
#
# Usage: bash benches/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]
#   default: 600 s for each of urdf, forest_file, dataset_index, pipeline_toml, mcap_recording,
#   wire, one after another.
# Seeds: the project's and the shared robots' URDFs, the default pipeline config and one more,
# and a tiny dataset and forest made here.
# Writes benches/results/fuzz.json (executions and crashes per target; ARMPOSE_FUZZ_JSON=FILE for
# another file, e.g. to run two lanes of targets at once on two cores); a crash's input is kept
# in benches/fuzz/artifacts/TARGET/ (turn it into a regression test and fix it).
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-600}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(urdf forest_file dataset_index pipeline_toml mcap_recording wire)
fuzz=benches/fuzz
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked

# Seeds.
seeds=$fuzz/seeds
mkdir -p "$seeds"/{urdf,forest_file,dataset_index,pipeline_toml,mcap_recording,wire}
for u in models/dual_wam/dual_wam.urdf models/franka_panda/panda.urdf common/robot/tests/data/*.urdf; do
  [ -f "$u" ] && cp "$u" "$seeds/urdf/$(basename "$u")"
done
{ cat models/dual_wam/dual_wam.urdf; printf '\0'; cat models/dual_wam/armpose.toml; } >"$seeds/urdf/dual_wam_with_description"
if [ ! -f "$seeds/forest_file/tiny.forest" ]; then
  cargo build --release -q -p armpose
  work=$(mktemp -d)
  ./target/release/armpose synth --frames 4 --size 80 60 --out "$work/ds" >/dev/null 2>&1
  ./target/release/armpose train --data "$work/ds" --out "$seeds/forest_file/tiny.forest" --overwrite \
    --trees 1 --max-depth 4 --fg-pixels 100 --bg-pixels 100 >/dev/null 2>&1
  { cat "$work/ds/manifest.json"; printf '\0'; cat "$work/ds/frames.jsonl"; } >"$seeds/dataset_index/tiny"
  rm -rf "$work"
fi
if [ ! -f "$seeds/mcap_recording/two_small_frames.mcap" ]; then
  cargo build --release -q -p armpose
  work=$(mktemp -d)
  # Small frames: the whole recording fits the inputs' size limit (-max_len).
  ./target/release/armpose synth --frames 2 --size 80 60 --out "$work/ds" >/dev/null 2>&1
  ./target/release/armpose export --data "$work/ds" --out "$seeds/mcap_recording/two_small_frames.mcap" --overwrite >/dev/null 2>&1
  rm -rf "$work"
fi
cp models/pipeline.toml "$seeds/pipeline_toml/default.toml"
cat >"$seeds/pipeline_toml/replay.toml" <<'EOF'
namespace = "fuzz"
status_every = 2.5
[source]
kind = "replay"
data = "data/test"
rate_hz = 30.0
lockstep = true
[stages.classify]
threads = 2
cpus = [0, 1]
args = ["--stride", "2"]
[stages.kinematics]
exec = "bin/my-kinematics"
EOF
head -c 4096 /dev/urandom >"$seeds/wire/random"

results=()
for t in "${targets[@]}"; do
  mkdir -p "$fuzz/corpus/$t" "$fuzz/artifacts/$t"
  log=$(mktemp)
  echo "== $t: $secs s"
  start=$(date +%s)
  status=0
  cargo fuzz run --fuzz-dir "$fuzz" --sanitizer none -O "$t" "$fuzz/corpus/$t" "$seeds/$t" -- \
    -max_total_time="$secs" -rss_limit_mb=4096 -max_len=65536 -timeout=10 \
    -artifact_prefix="$fuzz/artifacts/$t/" >"$log" 2>&1 || status=$?
  runs=$(grep -oE 'Done [0-9]+ runs' "$log" | grep -oE '[0-9]+' || echo 0)
  crashes=$(find "$fuzz/artifacts/$t" -type f | wc -l)
  cov=$(grep -oE 'cov: [0-9]+' "$log" | tail -1 | grep -oE '[0-9]+' || echo 0)
  echo "   $runs executions, coverage $cov, $crashes crash input(s), exit $status, $(( $(date +%s) - start )) s"
  [ "$status" -eq 0 ] || tail -30 "$log"
  results+=("{\"target\": \"$t\", \"seconds\": $secs, \"executions\": $runs, \"coverage_edges\": $cov, \"crash_inputs\": $crashes, \"exit\": $status}")
  rm -f "$log"
done
out=${ARMPOSE_FUZZ_JSON:-benches/results/fuzz.json}
mkdir -p "$(dirname "$out")"
{
  echo "{\"date\": \"$(date -u +%FT%TZ)\", \"cpu\": \"$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)\", \"targets\": ["
  (IFS=,; echo "${results[*]}")
  echo "]}"
} >"$out"
echo "wrote $out"
