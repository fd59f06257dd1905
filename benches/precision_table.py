#!/usr/bin/env python3
"""Summarises the `armpose eval --sequence` reports of benches/precision.sh.

Usage: python3 benches/precision_table.py OUT_DIR SEED [SEED ...]
Prints a Markdown table per sequence and per joint; writes benches/results/precision.json (or
$RESULT).
"""
import datetime
import json
import os
import statistics
import sys

METHODS = ["encoders", "votes", "dense", "tracked"]


def main() -> int:
    out, seeds = sys.argv[1], sys.argv[2:]
    rows, per_joint, extra = [], {}, {}
    for s in seeds:
        with open(os.path.join(out, f"eval{s}", "report.json")) as f:
            pc = json.load(f)["pose_correction"]
        rows.append({"seed": int(s), "frames": pc["frames"],
                     "arm_angles_deg": pc["arm_angles_deg"],
                     "wrist_position_m": pc.get("wrist_position_m", {}),
                     "all_position_m": pc["all_position_m"],
                     "dense_rejected_fraction": pc["dense_rejected_fraction"],
                     "dense_ms": pc["dense_ms"], "tracked_ms": pc.get("tracked_ms")})
        if "camera_pose_error" in pc:
            rows[-1]["camera_pose_error"] = pc["camera_pose_error"]
        arm = set(pc["arm_joints"]["joints"])
        for r in pc["angles"]:
            if r["joint"] in arm or r["joint"].startswith("head"):
                d = per_joint.setdefault(r["joint"], {m: [] for m in METHODS})
                for m in METHODS:
                    v = r.get(f"{m}_deg")
                    if v is not None:
                        d[m].append(v)
    med = lambda v: statistics.median(v) if v else None
    f = lambda v, k=1.0, p=2: "n/a" if v is None else f"{v * k:.{p}f}"
    print("| seed | arm angles deg: encoders / votes / dense / tracked | wrist cm: encoders / votes / dense / tracked | dense rejected | dense ms p50 / p99 | tracked ms p50 / p99 |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        a, w = r["arm_angles_deg"], r["wrist_position_m"]
        print(f"| {r['seed']} | {' / '.join(f(a.get(m)) for m in METHODS)} | "
              f"{' / '.join(f(w.get(m), 100, 1) for m in METHODS)} | {r['dense_rejected_fraction']:.2f} | "
              f"{f(r['dense_ms']['median'], p=1)} / {f(r['dense_ms']['p99'], p=1)} | "
              f"{f((r['tracked_ms'] or {}).get('median'), p=1)} / {f((r['tracked_ms'] or {}).get('p99'), p=1)} |")
    # How many sequences a method's arm angles are worse than the encoders' on: the encoders are
    # the reference, so their own entry is None (printed as "-"), not a comparison with themselves.
    worse = lambda m: None if m == "encoders" else sum(
        1 for r in rows if r["arm_angles_deg"].get(m) is not None and r["arm_angles_deg"][m] > r["arm_angles_deg"]["encoders"])
    summary = {m: {"arm_angles_deg_median_of_sequences": med([r["arm_angles_deg"].get(m) for r in rows if r["arm_angles_deg"].get(m) is not None]),
                   "wrist_position_m_median_of_sequences": med([r["wrist_position_m"].get(m) for r in rows if r["wrist_position_m"].get(m) is not None]),
                   "all_position_m_median_of_sequences": med([r["all_position_m"].get(m) for r in rows if r["all_position_m"].get(m) is not None]),
                   "sequences_worse_than_encoders": worse(m)}
               for m in METHODS}
    print()
    print("| all sequences (median) | " + " | ".join(METHODS) + " |")
    print("|---|" + "---|" * len(METHODS))
    print("| arm angles deg | " + " | ".join(f(summary[m]["arm_angles_deg_median_of_sequences"]) for m in METHODS) + " |")
    print("| wrist cm | " + " | ".join(f(summary[m]["wrist_position_m_median_of_sequences"], 100, 1) for m in METHODS) + " |")
    print("| all joints cm | " + " | ".join(f(summary[m]["all_position_m_median_of_sequences"], 100, 1) for m in METHODS) + " |")
    count = lambda v: "-" if v is None else str(v)
    print("| sequences worse than encoders (arm angles) | " + " | ".join(count(summary[m]["sequences_worse_than_encoders"]) for m in METHODS) + " |")
    cams = [r["camera_pose_error"] for r in rows if "camera_pose_error" in r]
    if cams:
        for key, unit in [("translation_mm", "mm"), ("rotation_deg", "deg")]:
            vals = {m: med([c[key].get(m) for c in cams if c[key].get(m) is not None]) for m in METHODS}
            for m in METHODS:
                summary[m][f"camera_{key}_median_of_sequences"] = vals[m]
            print(f"| camera pose {unit} | " + " | ".join(f(vals[m]) for m in METHODS) + " |")
    print()
    print("| joint (median of sequences, deg) | " + " | ".join(METHODS) + " |")
    print("|---|" + "---|" * len(METHODS))
    joints = {j: {m: med(v) for m, v in d.items()} for j, d in per_joint.items()}
    for j, d in joints.items():
        print(f"| {j} | " + " | ".join(f(d[m]) for m in METHODS) + " |")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    path = os.environ.get("RESULT") or os.path.join(root, "benches", "results", "precision.json")
    cpu = "unknown CPU"
    if os.path.exists("/proc/cpuinfo"):
        with open("/proc/cpuinfo") as fh:
            cpu = next((l.split(":", 1)[1].strip() for l in fh if l.startswith("model name")), cpu)
    with open(path, "w") as fh:
        json.dump({"machine": f"{cpu}, {os.cpu_count()} CPUs",
                   "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                   "sequences": rows, "summary": summary, "per_joint_deg": joints}, fh, indent=1)
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
