"""benches/README.md: robustness, fuzzing and the soak (fuzz.json, soak.json)."""

import statistics

from .common import ResultError, f, pct, span, table, thousands


FUZZ_TARGETS = {
    "urdf": "URDF text + `armpose.toml` into `Robot::from_text`, then forward kinematics",
    "forest_file": "bytes into the forest file's header and full decoder",
    "dataset_index": "`manifest.json` + `frames.jsonl` into `Dataset::open`",
    "pipeline_toml": "a pipeline config as `armpose up` loads it, then every stage's command line",
    "mcap_recording": "a ROS 2 recording opened for `--source mcap` against the default robot and played once",
    "wire": "bytes laid over `DepthHeader`, `JointEstimates` + `EncoderReading`, a pose status: the stages' "
            "checks and the joint-estimate correction",
}


FUZZ_ORDER = ["urdf", "forest_file", "dataset_index", "pipeline_toml", "mcap_recording", "wire"]


def fuzz(R):
    z = R("fuzz.json")
    targets = {t.text("target"): t for t in z["targets"]}
    for name in targets:
        if name not in FUZZ_TARGETS:
            raise ResultError(f"{z.file}: target '{name}' has no description in benches/tables.py (FUZZ_TARGETS)")
    seconds = statistics.mode([t.num("seconds") for t in targets.values()])
    rows = []
    for name in [n for n in FUZZ_ORDER if n in targets] + [n for n in targets if n not in FUZZ_ORDER]:
        t = targets[name]
        runs = thousands(t.num("executions"))
        if t.num("seconds") != seconds:
            why = "after the fixes below" if "fixes" in (t.get("note") or "") else f"on {t.text('date')[:10]}"
            runs += f" ({t.num('seconds')} s, {why})"
        rows.append([f"`{name}`", FUZZ_TARGETS[name], runs, str(t.num("coverage_edges")), str(t.num("crash_inputs"))])
    return (table(["target", "what it feeds", "executions", "coverage (edges)", "crashes open"], rows)
            + f"\n\n{z.text('cpu')}, `{z.text('command').split(' (')[0]}`"
            + (f" ({z.text('command').split(' (', 1)[1]}" if " (" in z.text("command") else "")
            + f", {seconds} s per target, {z.text('date')[:10]}.")


def soak(R):
    s = R("soak.json")
    kills = list(s["kills"])
    restarts = s["restarts"]
    survived = sum(1 for k in kills if k.get("pose_gap_s") is not None)
    killed = [st for st in restarts if st != "capture" or restarts.num(st)]
    gap, after = s.num("longest_pose_gap_s"), s.get("longest_gap_after_a_kill_s")
    rows = [
        ["poses per second", f(s.num("poses_per_s"), 1), "30"],
        [f"kills survived ({', '.join(f'{st} {restarts.num(st)}' for st in killed)})", f"{survived} of {len(kills)}", "all"],
        ["longest gap between poses", f"{f(gap, 2)} s" + (" (after a kill)" if after == gap else ""), "< 1 s per kill"],
        ["source ticks without a frame ready (frames lost at the source)", str(s.num("capture_ticks_without_a_frame")), "0"],
        ["depth sequence gaps seen by the newest-frame consumer (`echo depth`, its own skips)",
         f"{s.num('depth_seq_gaps_seen_by_echo')} of {thousands(s.num('depth_frames_seen'))} frames", "-"],
    ]
    if s.has("rss_growth_within_process_pct"):
        g = s["rss_growth_within_process_pct"]
        cells = []
        for name in g:
            e = g[name]
            if e.get("max") is None:
                cells.append(f"{name} - (no life long enough)")
                continue
            lives = e.num("measured")
            cells.append(f"{name} {pct(e.num('max'))}" + (f" (largest of {lives} lives)" if lives > 1 else ""))
        rows.append([f"RSS growth within a process's life (from {s.num('rss_settle_s'):g} s after its start to "
                     f"just before its kill or the end; lives of at least {s.num('rss_min_life_s'):g} s)",
                     ", ".join(cells), "< 5 %"])
    else:
        grow = s["rss_growth_pct"]
        whole = [n for n in ("launcher", "capture") if grow.has(n) and not (n in restarts.keys() and restarts.num(n))]
        rows.append(["RSS growth from minute 1 to the end, processes never restarted",
                     ", ".join(f"{n} {pct(grow.num(n))}" for n in whole)
                     + " (the restarted stages' growth within a process is not in this run's JSON)", "< 5 %"])
    end = s["rss_kib_at_end"]
    mib = lambda n: end.num(n) / 1024
    stages = [n for n in end if not n.startswith("echo")]
    echoes = [mib(n) for n in end if n.startswith("echo")]
    where = f" on {s.text('machine')}" if s.has("machine") else ""
    when = f", {s.text('date_utc')[:10]}" if s.has("date_utc") else ""
    return (table(["figure", "measured", "goal"], rows)
            + f"\n\n`python3 benches/soak.py --minutes {s.num('minutes'):g}`{where}{when}. RSS at the end: "
            + ", ".join(f"{n} {mib(n):.0f} MiB" for n in sorted(stages, key=mib, reverse=True))
            + (f", each `echo` {span(echoes, 0)} MiB" if echoes else "") + ".")
