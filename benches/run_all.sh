#!/usr/bin/env bash
# Reruns every benchmark of the project and writes the results under benches/results/:
#   kernels.json      criterion medians: render, classify (stride 1/2, 1/2 threads), votes,
#                     mean-shift of all joints, one kinematic correction
#   transport.json    one hop through iceoryx2 vs a Unix-socket copy, 4 KB..2.4 MB, polling and
#                     sleeping receivers (+ transport_p50.png, transport_p99.png)
#   pipeline.json     the real service set: 30 Hz replay for 60 s, lockstep, kill -9 to next pose
#                     (+ pipeline_latency_cdf.png, pipeline_stages.png)
#   render_vs_pybullet.json, render_vs_pybullet_accuracy.json   only when pybullet and numpy are
#                     installed (pip install pybullet numpy)
# Run it on an otherwise idle machine; it takes about 10 minutes after the build.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --workspace --bins --benches
# Fresh criterion results only: kernels.json below collects every estimate under target/criterion.
rm -rf target/criterion
cargo bench -p armpose-benches --bench render
cargo bench -p armpose-benches --bench classify
python3 - <<'PY'
import json, pathlib, platform, datetime
root = pathlib.Path("target/criterion")
out = {}
for est in sorted(root.glob("*/*/new/estimates.json")):
    group, name = est.parts[-4], est.parts[-3]
    e = json.loads(est.read_text())
    out[f"{group}/{name}"] = {"median_ms": e["median"]["point_estimate"] / 1e6,
                              "ci_ms": [e["median"]["confidence_interval"]["lower_bound"] / 1e6,
                                        e["median"]["confidence_interval"]["upper_bound"] / 1e6]}
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "")
# No "command" field: this script is the command (benches/README.md names it beside the tables).
report = {"machine": {"cpu": cpu, "cores": __import__("os").cpu_count()},
          "date": datetime.datetime.utcnow().isoformat() + "Z",
          "benchmarks": out}
pathlib.Path("benches/results/kernels.json").write_text(json.dumps(report, indent=2))
for k, v in out.items():
    print(f"{k:55s} {v['median_ms']:9.3f} ms")
PY
target/release/transport
target/release/pipeline
if python3 -c "import pybullet" 2>/dev/null; then
    python3 benches/render_vs_pybullet.py 30
    if python3 -c "import numpy" 2>/dev/null; then
        python3 benches/render_vs_pybullet.py accuracy
    else
        echo "numpy not installed: render accuracy comparison skipped (pip install numpy)"
    fi
else
    echo "pybullet not installed: render comparison skipped (pip install pybullet)"
fi
