"""benches/README.md: the pipeline (pipeline.json)."""

from .common import METHODS, bold, f, machine_line, span, table, verdict


PIPELINE_RUNS = [("at_30hz", "30 Hz, real-time priority"),
                 ("at_30hz_fixed_stride", "30 Hz, classify's stride fixed at 2"),
                 ("at_30hz_ordinary_scheduling", "30 Hz, ordinary scheduling"),
                 ("lockstep", "lockstep (as fast as it goes)")]


def pipeline(R):
    p = R("pipeline.json")
    rows = []
    for key, label in PIPELINE_RUNS:
        run = p[key]
        lat, st, sk = run["latency_ms"], run["stages"], run["skipped"]
        rows.append([label, str(run.num("poses")), f(run.num("fps"), 1), f(lat.num("p50"), 1),
                     bold(f(lat.num("p99"), 1)), f(lat.num("max"), 1),
                     f"{f(st['classify'].num('p50_ms'), 1)} / {f(st['classify'].num('p99_ms'), 1)}",
                     f"{f(st['kinematics'].num('p50_ms'), 1)} / {f(st['kinematics'].num('p99_ms'), 1)}",
                     " / ".join(str(sk.num(s)) for s in ["classify", "vote", "kinematics"])])
    main, fixed = p["at_30hz"], p["at_30hz_fixed_stride"]
    mt = main["methods"]
    deg = 180.0 / 3.141592653589793
    errors = [
        ["arm angles, deg"] + [f(mt["arm_angles_rad"].num(m) * deg, 2) for m in METHODS],
        ["wrist positions, cm"] + [f(mt["wrist_position_m"].num(m) * 100, 1) for m in METHODS],
        ["all joint positions, cm"] + [f(mt["all_position_m"].num(m) * 100, 1) for m in METHODS],
    ]
    kills = p["kill9_to_next_pose_ms"]
    kill_text = ", ".join(f"{s} {span(list(kills[s]), 0)} ms" for s in kills)
    skipped = sum(main["skipped"].num(s) for s in main["skipped"])
    poses = main.num("poses")
    rate_ok = round(main.num("fps")) >= 30 and skipped <= 0.001 * (poses + skipped)
    p99, p99_fixed = main["latency_ms"].num("p99"), fixed["latency_ms"].num("p99")
    kin99 = main["stages"]["kinematics"].num("p99_ms")
    return (machine_line(p["machine"]) + "\n\n"
            + table(["run", "poses", "per s", "capture -> pose p50 ms", "p99 ms", "max ms",
                     "classify p50 / p99 ms", "kinematics p50 / p99 ms", "skipped c / v / k"], rows)
            + "\n\n"
            + table([f"pose error at 30 Hz (medians; votes and dense run by the bench on "
                     f"{main.num('method_frames')} of the frames)"] + METHODS, errors)
            + f"\n\nA killed stage is back with a pose: {kill_text}. The goals: 30 Hz on 2 cores with at most "
            f"0.1 % skipped: {verdict(rate_ok)} ({skipped} of {poses + skipped} frames skipped); end-to-end p99 at most "
            f"33 ms: {verdict(p99 <= 33)} in this run ({f(p99, 1)} ms; with the stride fixed at 2, "
            f"{f(p99_fixed, 1)} ms); the kinematics stage's 10 ms p99: {verdict(kin99 <= 10)} ({f(kin99, 1)} ms).")
