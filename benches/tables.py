#!/usr/bin/env python3
"""Writes the result tables of README.md and benches/README.md from benches/results/*.json.

Every such table sits in a block between two marker lines, which stay:

    <!-- table:NAME -->
    (written by this script)
    <!-- /table:NAME -->

and NAME is one of the generators in BLOCKS below, each of which reads one or a few result files
and returns the block's Markdown (the table, and where useful a sentence quoting its figures).

Usage:
    python3 benches/tables.py            rewrite every block in place
    python3 benches/tables.py --check    exit 1, with a diff, if any block is not what the results
                                         give (or a marker names no generator, or a generator's
                                         block is missing); exit 0 otherwise
    --results DIR                        read the result files from DIR instead of benches/results

Standard library only (Python 3.11).
"""

import argparse
import difflib
import json
import os
import re
import statistics
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "benches", "results")
METHODS = ["encoders", "votes", "dense", "tracked"]
OPEN = re.compile(r"^<!-- table:([A-Za-z0-9_-]+) -->$")
CLOSE = re.compile(r"^<!-- /table:([A-Za-z0-9_-]+) -->$")


class ResultError(Exception):
    """A result file that cannot give a block: missing, unreadable, or without a key."""


class Node:
    """A JSON object or array from a result file that names the file and key when one is missing."""

    def __init__(self, value, file, path=""):
        self.value, self.file, self.path = value, file, path

    def _key(self, key):
        return f"{self.path}[{key}]" if isinstance(key, int) else (
            f"{self.path}.{key}" if self.path else str(key))

    def _wrap(self, value, key):
        if isinstance(value, (dict, list)):
            return Node(value, self.file, self._key(key))
        return value

    def has(self, key):
        v = self.value
        return key in v if isinstance(v, dict) else isinstance(key, int) and -len(v) <= key < len(v)

    def __getitem__(self, key):
        if not self.has(key):
            raise ResultError(f"{self.file}: no key '{self._key(key)}'")
        return self._wrap(self.value[key], key)

    def get(self, key, default=None):
        return self[key] if self.has(key) else default

    def num(self, key):
        """A number (an int or a float, never null) at `key`."""
        v = self[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ResultError(f"{self.file}: '{self._key(key)}' is {json.dumps(v)}, not a number")
        return v

    def text(self, key):
        v = self[key]
        if not isinstance(v, str):
            raise ResultError(f"{self.file}: '{self._key(key)}' is {json.dumps(v)}, not a string")
        return v

    def keys(self):
        if not isinstance(self.value, dict):
            raise ResultError(f"{self.file}: '{self.path}' is not an object")
        return list(self.value)

    def __iter__(self):
        if isinstance(self.value, list):
            return (self._wrap(v, i) for i, v in enumerate(self.value))
        return iter(self.keys())

    def __len__(self):
        return len(self.value)


class Results:
    """The result files, each read once."""

    def __init__(self, folder):
        self.folder, self.cache = folder, {}

    def __call__(self, name):
        if name not in self.cache:
            path = os.path.join(self.folder, name)
            try:
                with open(path) as f:
                    self.cache[name] = Node(json.load(f), f"benches/results/{name}")
            except FileNotFoundError:
                raise ResultError(f"benches/results/{name}: no such file") from None
            except (OSError, ValueError) as e:
                raise ResultError(f"benches/results/{name}: cannot read it: {e}") from None
        return self.cache[name]


# ---------------------------------------------------------------------------------------------
# Formatting


def f(v, p):
    return f"{v:.{p}f}"


def thousands(n):
    return f"{n:,}".replace(",", " ")


def ms(v, p=None):
    """Milliseconds as the tables write them: 3 significant places at most, two decimals below 1."""
    if p is None:
        p = 0 if v >= 100 else (1 if v >= 1 else 2)
    return f"{f(v, p)} ms"


def us(v):
    return f"{f(v, 0 if v >= 100 else 1)} us"


def cpu_name(cpu):
    return cpu.replace("(R)", "").replace("(TM)", "").strip()


def bold(s, on=True):
    return f"**{s}**" if on else s


def verdict(met):
    return "met" if met else "**not met**"


def pct(v):
    s = f"{v:+.1f} %"
    return "0.0 %" if s in ("+0.0 %", "-0.0 %") else s


def span(values, p):
    lo, hi = f(min(values), p), f(max(values), p)
    return lo if lo == hi else f"{lo}-{hi}"


def table(header, rows):
    line = lambda cells: "|" + "|".join(f" {c} " if c else " " for c in cells) + "|"
    return "\n".join([line(header), "|" + "---|" * len(header)] + [line(r) for r in rows])


def utc_date(stamp):
    """'2026-12-14T05:27:55.36Z' -> '2026-12-14 05:27 UTC'."""
    m = re.match(r"(\d{4}-\d\d-\d\d)[T ](\d\d:\d\d)", stamp)
    return f"{m.group(1)} {m.group(2)} UTC" if m else stamp


# ---------------------------------------------------------------------------------------------
# README.md: What it reaches


def what_it_reaches(R):
    pipe, kern, ship = R("pipeline.json"), R("kernels.json"), R("eval_dual_wam_shipped.json")
    prec, paper, panda = R("precision.json"), R("paper/paper.json"), R("precision_panda.json")
    run = pipe["at_30hz"]
    skipped = sum(run["skipped"].num(s) for s in run["skipped"])
    lat = run["latency_ms"]
    b = kern["benchmarks"]
    sm = prec["summary"]
    n = len(prec["sequences"])
    arm = {m: sm[m].num("arm_angles_deg_median_of_sequences") for m in METHODS}
    wrist = {m: sm[m].num("wrist_position_m_median_of_sequences") * 100 for m in METHODS}
    ps = panda["summary"]
    cam_t = ps["encoders"].num("camera_translation_mm_median_of_sequences")
    cam_r = ps["encoders"].num("camera_rotation_deg_median_of_sequences")
    rows = [
        ["the service set at the sensor's rate",
         f"{run.num('fps'):.0f} Hz on {pipe['machine'].num('cores')} cores, capture-to-pose p50 "
         f"{f(lat.num('p50'), 1)} ms, p99 {f(lat.num('p99'), 1)} ms, "
         + ("no frame skipped" if skipped == 0 else f"{skipped} of {run.num('poses')} frames skipped")],
        ["classification, every pixel of 640 x 480, 5 trees",
         f"{ms(b['classify/full_frame_stride1_2t'].num('median_ms'))} on 2 threads (stride 2: "
         f"{ms(b['classify/full_frame_stride2_2t'].num('median_ms'))})"],
        [f"the shipped forest on {ship.num('frames')} held-out frames",
         f"mean part F1 {f(ship.num('mean_f1'), 3)}, mAP at 0.05 m {f(ship.num('map_0.05'), 3)}"],
        [f"arm joint angles, {n} held-out 30 Hz sequences (median)",
         f"encoders {f(arm['encoders'], 2)} deg, dense fit {f(arm['dense'], 2)}, tracked {f(arm['tracked'], 2)}"],
        ["wrist positions, same sequences",
         f"encoders {f(wrist['encoders'], 1)} cm, dense fit {f(wrist['dense'], 1)}, tracked {f(wrist['tracked'], 1)}"],
        ["the paper's findings, reproduced in one run ([page](benches/results/paper/index.md))",
         paper_summary(paper)],
        [f"the Panda, external camera recorded {cam_t:.0f} mm / {cam_r:.0f} deg off",
         f"arm angles {f(ps['encoders'].num('arm_angles_deg_median_of_sequences'), 2)} -> "
         f"{f(ps['tracked'].num('arm_angles_deg_median_of_sequences'), 2)} deg, joint positions "
         f"{f(ps['encoders'].num('all_position_m_median_of_sequences') * 100, 1)} -> "
         f"{f(ps['tracked'].num('all_position_m_median_of_sequences') * 100, 1)} cm (tracked)"],
    ]
    return table(["", "figure"], rows)


PAPER_SHORT = {"6": "samples per leaf", "7": "class weighting", "8": "training-set size",
               "9": "pre-segmented labels", "11": "pre-segmented joints"}


def paper_figure(v):
    m = re.match(r"Fig\. (\d+)", v.text("figure"))
    if not m or m.group(1) not in PAPER_SHORT:
        raise ResultError(f"{v.file}: '{v.path}.figure' is {v.text('figure')!r}, a figure tables.py does not know")
    return m.group(1)


def paper_summary(paper):
    vs = list(paper["verdicts"])
    agree = [PAPER_SHORT[paper_figure(v)] for v in vs if v["agrees"] is True]
    parts = [f"{len(agree)} of {len(vs)} agree" + (f" ({', '.join(agree)})" if agree else "")]
    f8, f11 = paper["fig8"], paper["fig11"]
    for v in vs:
        fig = paper_figure(v)
        if v["agrees"] is True:
            continue
        if fig == "8":
            gain = f8.num("f1_gain_per_doubling_last")
            parts.append(f"{'still gaining' if gain > 0.01 else 'no longer gaining'} at "
                         f"{f8['sizes'].num(-1)} images")
        elif fig == "11":
            pre, bg = map_at(f11["map_curve_presegmented"], 0.05), map_at(f11["map_curve_with_background"], 0.05)
            parts.append(f"pre-segmented depth finds the joints {'better' if pre > bg else 'worse'} "
                         f"(mAP@0.05 {f(pre, 2)} vs {f(bg, 2)})")
        else:
            parts.append(f"{PAPER_SHORT[fig]}: {v.text('verdict')}")
    return "; ".join(parts)


def map_at(curve, threshold):
    for point in curve:
        if abs(point.num(0) - threshold) < 1e-9:
            return point.num(1)
    raise ResultError(f"{curve.file}: '{curve.path}' has no point at {threshold} m")


# ---------------------------------------------------------------------------------------------
# benches/README.md: rendering


def render_speed(R):
    r = R("render_vs_pybullet.json")
    a, p = r["armpose"], r["pybullet"]
    rows = [["armpose rasteriser (kinematics + rendering)", f(a.num("median_ms"), 1), f(a.num("min_ms"), 1),
             thousands(a.num("robot_pixels"))],
            ["pybullet ER_TINY_RENDERER", f(p.num("median_ms"), 1), f(p.num("min_ms"), 1),
             thousands(p.num("robot_pixels"))]]
    machine = r.text("machine")
    where = (f"a {r.num('cpus')}-CPU VM whose CPU the JSON does not name" if machine == "vm"
             else f"{machine}, {r.num('cpus')} CPUs")
    return (table(["renderer (1 thread, 640 x 480)", "median ms / frame", "min ms", "robot pixels"], rows)
            + f"\n\n{a.num('frames')} frames each on {where}: armpose "
            f"{f(r.num('speedup_median'), 1)}x faster by the median.")


def render_accuracy(R):
    now, before = R("render_vs_pybullet_accuracy.json"), R("render_vs_pybullet_accuracy_before_mesh_fix.json")
    rows = []
    for i, r in enumerate([now, before]):
        s = r["summary"]
        first = i == 0
        machine = f"{r.text('machine')}, {r.num('cpus')} cores" if first else \
            "the same, meshes loaded with `merge_meshes(true)` (before the fix)"
        command = f"`{r.text('command')}`" if first else (
            "the same" if r.text("command").startswith(now.text("command")) else f"`{r.text('command')}`")
        goal = s["goal_met"]
        if not isinstance(goal, bool):
            raise ResultError(f"{r.file}: 'summary.goal_met' is {json.dumps(goal)}, not true or false")
        rows.append([
            machine, command, str(s.num("frames")),
            f"{bold(f(s.num('iou_min'), 4 if first else 3), first)} / {f(s.num('iou_median'), 4 if first else 3)}",
            f"{bold(f(s.num('median_abs_dz_mm_max'), 3) + ' mm', first)} / {f(s.num('median_abs_dz_mm_median'), 3)} mm",
            f"{f(s.num('p95_abs_dz_mm_max'), 3)} mm" if s.num("p95_abs_dz_mm_max") < 1 else f"{s.num('p95_abs_dz_mm_max'):.0f} mm",
            "met" if goal else "not met"])
    frames = list(now["frames"])
    worst = max(fr.num("only_ours") + fr.num("only_pybullet") for fr in frames)
    off = now["summary"].num("mismatch_off_silhouette_max")
    where = "all lie on the silhouette" if off == 0 else f"up to {off} in a frame lie off the silhouette"
    return (table(["machine (`lscpu`)", "command", "frames", "mask IoU, min / median",
                   "median \\|dz\\| per frame, max / median", "p95 \\|dz\\|, max",
                   "goal (IoU >= 0.995, median <= 1 mm, every frame)"], rows)
            + f"\n\nThe differing mask pixels (at most {worst} in a frame) {where}.")


def machine_line(m, date=None):
    s = f"Machine: {cpu_name(m.text('cpu'))}, {m.num('cores')} cores"
    return s + (f"; {date}." if date else ".")


def render_kernels(R):
    k = R("kernels.json")
    b = k["benchmarks"]
    rows = [["Panda, ideal sensor, 640 x 480 (`panda_ideal_640x480`)",
             ms(b["render/panda_ideal_640x480_1t"].num("median_ms"), 1),
             ms(b["render/panda_ideal_640x480_2t"].num("median_ms"), 1)],
            ["default robot in the room, Kinect model: render + projector shadow pass + sensor model + "
             "ground truth (`dual_wam_room_kinect_640x480`)",
             ms(b["render/dual_wam_room_kinect_640x480_1t"].num("median_ms"), 0),
             ms(b["render/dual_wam_room_kinect_640x480_2t"].num("median_ms"), 0)]]
    return (machine_line(k["machine"], f"criterion medians of {utc_date(k.text('date'))}") + "\n\n"
            + table(["benchmark", "1 thread", "2 threads"], rows))


# ---------------------------------------------------------------------------------------------
# benches/README.md: the forest


def by_name(items, key="name"):
    return {it.text(key): it for it in items}


def shipped_forest(R):
    e = R("eval_dual_wam_shipped.json")
    parts, joints = by_name(e["parts"]), by_name(e["joints"])

    def part(n):
        if n not in parts:
            raise ResultError(f"{e.file}: no part '{n}' in 'parts'")
        return parts[n].num("f1")

    def joint(n, k="ap"):
        if n not in joints:
            raise ResultError(f"{e.file}: no joint '{n}' in 'joints'")
        return joints[n].num(k)

    sides = ["left", "right"]
    rows = [
        ["F1 upper arm / forearm / lower wrist / upper wrist"]
        + [" / ".join(f(part(f"{s}_{p}"), 2) for p in ["upper_arm", "forearm", "lower_wrist", "upper_wrist"]) for s in sides],
        ["F1 fingers (left, middle, right)"]
        + [" / ".join(f(part(f"{s}_finger_{p}"), 2) for p in ["left", "middle", "right"]) for s in sides],
        ["AP at 0.05 m, shoulder (j2)"] + [f(joint(f"{s}_j2"), 2) for s in sides],
        ["AP at 0.05 m, elbow (j4)"] + [f(joint(f"{s}_j4"), 2) for s in sides],
        ["AP at 0.05 m, wrist (j6)"] + [f(joint(f"{s}_j6"), 2) for s in sides],
        ["AP at 0.05 m where the joint is also inside the image (`ap_in_view`): shoulder / elbow / wrist"]
        + [" / ".join(f(joint(f"{s}_{j}", "ap_in_view"), 2) for j in ["j2", "j4", "j6"]) for s in sides],
    ]
    curve = e["map_curve"]

    def mp(t):
        for point in curve:
            if abs(point.num("threshold") - t) < 1e-9:
                return point.num("map")
        raise ResultError(f"{e.file}: 'map_curve' has no point at {t} m")

    roles = e["roles"]
    role_aps = [r.num("ap") for role in ["shoulder", "elbow", "wrist"] for r in roles[role]]
    return (table(["", "left", "right"], rows)
            + f"\n\nMean part F1 **{f(e.num('mean_f1'), 3)}**. mAP: {f(mp(0.02), 3)} at 0.02 m, "
            f"**{f(e.num('map_0.05'), 3)} at 0.05 m**, {f(mp(0.10), 3)} at 0.10 m, {f(mp(0.20), 3)} at 0.20 m. "
            f"The goal (AP at 0.05 m of at least 0.9 for every shoulder, elbow and wrist) is "
            f"{verdict(min(role_aps) >= 0.9)}.")


def paper_table(R):
    p = R("paper/paper.json")
    plan, m = p["plan"], p["machine"]
    steps = list(p["steps"])
    peak = max(s.num("max_rss_mb") for s in steps)
    peak_step = next(s.text("name") for s in steps if s.num("max_rss_mb") == peak)
    size = re.search(r"_n(\d+)_", peak_step)
    peak_what = f" (the {size.group(1)}-image forest)" if size and peak_step.startswith("train_") else ""
    verdicts = {paper_figure(v): v for v in p["verdicts"]}
    for fig in ["6", "7", "8", "9", "11"]:
        if fig not in verdicts:
            raise ResultError(f"{p.file}: no verdict for Fig. {fig} in 'verdicts'")

    def said(fig):
        return verdicts[fig].text("verdict")

    f6, f7, f8, f9, f11 = p["fig6"], p["fig7"], p["fig8"], p["fig9"], p["fig11"]
    sizes6, f1s6 = list(f6["leaf_sizes"]), list(f6["mean_f1"])
    chosen = f6.num("chosen")
    if chosen not in sizes6 or 15 not in sizes6:
        raise ResultError(f"{p.file}: 'fig6.leaf_sizes' lacks the chosen size {chosen} or the paper's 15")
    pre9, bg9 = list(f9["presegmented"]), list(f9["with_background"])
    better9 = sum(1 for a, b in zip(pre9, bg9) if a > b)
    pre11, bg11 = map_at(f11["map_curve_presegmented"], 0.05), map_at(f11["map_curve_with_background"], 0.05)
    sizes8 = list(f8["sizes"])
    fig8_note = ""
    if said("8") != "agrees" and f8.num("f1_gain_per_doubling_last") > 0.01:
        fig8_note = f", still rising at {sizes8[-1]}"
    rows = [
        ["Fig. 6, samples per leaf",
         f"best {chosen} (validation F1 {f(f1s6[sizes6.index(chosen)], 3)}); 15 gives {f(f1s6[sizes6.index(15)], 3)}",
         f"15, by grid search: {said('6')}"],
        ["Fig. 7, class weighting",
         f"{f7.num('gain_small'):+.3f} F1 on the {len(f7['small_parts'])} smallest parts, "
         f"{f7.num('gain_large'):+.3f} on the {len(f7['parts']) - len(f7['small_parts'])} largest",
         f"helps the small parts: {said('7')}"],
        ["Fig. 8, training images",
         f"mean F1 {' / '.join(f(v, 3) for v in f8['mean_f1'])} at {' / '.join(str(s) for s in sizes8)}",
         f"little gain beyond a few thousand: {said('8')}{fig8_note}"],
        ["Fig. 9, pre-segmented depth",
         f"mean F1 {f(statistics.mean(pre9), 3)} against {f(statistics.mean(bg9), 3)}, better on {better9} of {len(pre9)} parts",
         f"labels better: {said('9')}"],
        ["Fig. 11, joints",
         f"mAP@0.05 {f(pre11, 3)} pre-segmented against {f(bg11, 3)}",
         f"about as well: {said('11')}" + (f" ({pre11 - bg11:+.3f})" if said("11") != "agrees" else "")],
    ]
    return (f"The full run on {cpu_name(m.text('cpu'))} ({m.num('cores')} cores, {p.text('date_utc')[:10]}): "
            f"{p.num('total_step_s') / 60:.1f} min for its {len(steps)} steps, peak memory "
            f"{peak / 1000:.1f} GB{peak_what}. Forests of {plan.num('trees')} trees, depth "
            f"{plan.num('max_depth')}, the paper's inference, {plan.num('test_frames')} test frames:\n\n"
            + table(["figure", "ours", "the paper's finding"], rows))


def panda_eval(R):
    e = R("eval_panda.json")
    parts, joints = by_name(e["parts"]), by_name(e["joints"])
    short = lambda n: n.removeprefix("panda_")
    links = [n for n in parts if n != "background" and "finger" not in n]
    fingers = [n for n in parts if "finger" in n]
    arm_joints = [n for n in joints if "finger" not in n]
    finger_joints = [n for n in joints if "finger" in n]
    pc = e["pose_correction"]
    curve = {round(pt.num("threshold"), 2): pt.num("map") for pt in e["map_curve"]}
    for t in (0.05, 0.10, 0.20):
        if t not in curve:
            raise ResultError(f"{e.file}: 'map_curve' has no point at {t} m")
    sources = e["vote_sources"]
    alone = []
    for j in sources:
        src = list(sources[j])
        alone.append(f"{' and '.join(short(s) for s in src)} alone for {short(j)}")
    a, pos = pc["arm_angles_deg"], pc["all_position_m"]
    rows = [
        ["mean part F1", f"{f(e.num('mean_f1'), 3)} ("
         + ", ".join(f"{short(n)} {f(parts[n].num('f1'), 2)}" for n in links)
         + ", fingers " + " / ".join(f(parts[n].num("f1"), 2) for n in fingers) + ")"],
        ["AP at 0.05 m", ", ".join(f"{short(n)} {f(joints[n].num('ap'), 2)}" for n in arm_joints)
         + ", fingers " + " / ".join(f(joints[n].num("ap"), 2) for n in finger_joints)],
        ["mAP at 0.05 / 0.10 / 0.20 m", " / ".join(f(curve[t], 3) for t in (0.05, 0.10, 0.20))],
        ["vote sources chosen by `tune-votes`", (", ".join(alone) or "none") + "; every part it may for the others"],
        ["position scale chosen by `tune-votes`", f"{pc.num('position_sigma_m'):g} m"],
        ["pose correction (camera pose known exactly)",
         f"arm angles: encoders {f(a.num('encoders'), 2)}, votes {f(a.num('votes'), 2)}, dense {f(a.num('dense'), 2)} deg; "
         f"joint positions: encoders {f(pos.num('encoders') * 100, 2)}, votes {f(pos.num('votes') * 100, 2)}, "
         f"dense {f(pos.num('dense') * 100, 2)} cm"],
    ]
    return table(["", "figure"], rows)


def inference_speed(R):
    k = R("kernels.json")
    b = k["benchmarks"]
    g = lambda name: b[f"classify/{name}"].num("median_ms")
    full2 = g("full_frame_stride1_2t")
    if full2 <= 25:
        goal = "met" + (" with no margin" if 25 - full2 < 0.5 else "")
    elif full2 <= 33:
        goal = "met for 33 ms, **not met** for 25 ms"
    else:
        goal = "**not met**"
    vm = g("votes_2t") + g("meanshift_all_joints_2t")
    rows = [
        ["classify, every pixel, clean-up included", ms(g("full_frame_stride1_1t")), bold(ms(full2)),
         f"33 ms (sensor rate); 25 ms (the pipeline's budget): {goal}"],
        ["classify, stride 2 (the pipeline's default)", ms(g("full_frame_stride2_1t")), ms(g("full_frame_stride2_2t")), ""],
        ["clean-up by connected pieces, every pixel", ms(g("piece_cleanup_stride1")), "", ""],
        ["votes (K = 1024 per joint)", "", ms(g("votes_2t")), ""],
        ["mean-shift and the choice of modes by the bones, 30 joints", "", ms(g("meanshift_all_joints_2t")),
         f"votes + mean-shift 5 ms: {verdict(vm <= 5)} ({ms(vm, 1)})"],
        ["one joint-estimate correction (24 unknowns, 30 estimates)", ms(g("kinematic_correction")), "", ""],
    ]
    return (machine_line(k["machine"], f"criterion medians of {utc_date(k.text('date'))}") + "\n\n"
            + table(["benchmark", "1 thread", "2 threads", "goal"], rows))


def sklearn(R):
    s = R("forest_vs_sklearn.json")
    ours, sk = s["ours"], s["sklearn"]
    prm = sk["params"]
    diff = s.num("mean_f1_difference_ours_minus_sklearn")
    machine = s.text("machine")
    where = (f"on a {s.num('cpus')}-CPU VM whose CPU the JSON does not name" if machine == "vm"
             else f"on {machine}, {s.num('cpus')} CPUs")
    rows = [["mean per-part F1", bold(f(ours.num("mean_f1"), 3)), f(sk.num("mean_f1"), 3)],
            ["training", f"{f(ours.num('train_s'), 1)} s",
             f"fit {f(sk.num('fit_s'), 1)} s; + {f(sk.num('features_s'), 1)} s feature precomputation "
             f"(+{f(sk.num('reading_s'), 1)} s reading)"]]
    return (f"The same {s['samples'].num('images')} training images and {thousands(s['samples'].num('count'))} "
            f"sampled pixels, scikit-learn's RandomForestClassifier ({prm.num('n_estimators')} trees, "
            f"{prm.num('max_features')} features, {prm.num('min_samples_leaf')} samples per leaf, "
            f"{prm.text('criterion').capitalize()}, {prm.num('n_jobs')} jobs) on a precomputed pool of "
            f"{sk['probes'].num('count')} probe pairs of our kind, both scored on the same "
            f"{s['test_pixels'].num('count') / 1e6:.2f} M test pixels ({where}):\n\n"
            + table(["", "ours", "scikit-learn"], rows)
            + f"\n\nOurs is {'within' if diff >= -0.01 else '**outside**'} the bar (at most 0.01 below "
            f"scikit-learn's F1) and trains {f(s['ratios'].num('sklearn_fit_over_ours'), 1)}x faster; with our "
            f"clean-up by connected pieces the same forest scores {f(ours.num('mean_f1_with_cleanup'), 3)}.")


# ---------------------------------------------------------------------------------------------
# benches/README.md: the pose correction (benches/precision.sh)


def precision_machine(r):
    if r.has("machine") and r.has("date"):
        return f"Machine: {r.text('machine')} ({r.text('date')[:10]}).\n\n"
    return ""


def precision_sequences(name):
    def gen(R):
        r = R(name)
        rows, dense_p99, tracked_p99 = [], [], []
        for s in r["sequences"]:
            a, w, d, t = s["arm_angles_deg"], s["wrist_position_m"], s["dense_ms"], s["tracked_ms"]
            rows.append([str(s.num("seed")),
                         " / ".join(f(a.num(m), 2) for m in METHODS),
                         " / ".join(f(w.num(m) * 100, 1) for m in METHODS),
                         f(s.num("dense_rejected_fraction"), 2),
                         f"{f(d.num('median'), 1)} / {f(d.num('p99'), 1)}",
                         f"{f(t.num('median'), 1)} / {f(t.num('p99'), 1)}"])
            dense_p99.append(d.num("p99"))
            tracked_p99.append(t.num("p99"))
        seqs = list(r["sequences"])
        above = sum(1 for v in tracked_p99 if v > 10)
        return (precision_machine(r)
                + table(["seed", "arm angles deg: encoders / votes / dense / tracked",
                         "wrist cm: encoders / votes / dense / tracked", "dense rejected",
                         "dense ms p50 / p99", "tracked ms p50 / p99"], rows)
                + f"\n\nTime per frame on one core: the dense fit p50 "
                f"{span([x['dense_ms'].num('median') for x in seqs], 1)} ms, p99 {span(dense_p99, 1)} ms; "
                f"tracked p50 {span([x['tracked_ms'].num('median') for x in seqs], 1)} ms, p99 "
                f"{span(tracked_p99, 1)} ms: the goal of 10 ms p99 (tracked) is {verdict(above == 0)}"
                + (f" ({above} of {len(seqs)} sequences above it)." if above else "."))
    return gen


def worse_cell(sm, m, n, strong):
    if m == "encoders":
        return ""
    return bold(f"{sm[m].num('sequences_worse_than_encoders')} of {n}", strong)


def precision_summary(R):
    r = R("precision.json")
    sm, n = r["summary"], len(r["sequences"])
    arm = {m: sm[m].num("arm_angles_deg_median_of_sequences") for m in METHODS}
    wr = {m: sm[m].num("wrist_position_m_median_of_sequences") * 100 for m in METHODS}
    worse = {m: sm[m].num("sequences_worse_than_encoders") for m in METHODS if m != "encoders"}
    strong = {"encoders": False, "votes": False, "dense": True, "tracked": True}
    rows = [
        ["arm angles"] + [bold(f"{f(arm[m], 2)} deg", strong[m]) for m in METHODS]
        + [f"0.5 / 0.25 deg: {verdict(arm['dense'] <= 0.5 and arm['tracked'] <= 0.25)}"],
        ["wrist position"] + [bold(f"{f(wr[m], 1)} cm", strong[m]) for m in METHODS]
        + [f"1.0 cm / 5 mm: {verdict(wr['dense'] <= 1.0 and wr['tracked'] <= 0.5)}"],
        ["sequences with arm angles worse than the encoders"] + [worse_cell(sm, m, n, strong[m]) for m in METHODS]
        + [f"0: {verdict(worse['dense'] == 0 and worse['tracked'] == 0)}"],
    ]
    return table(["median of the sequences"] + METHODS + ["goal dense / tracked"], rows)


def precision_joints(R):
    r = R("precision.json")
    pj = r["per_joint_deg"]
    row = lambda label, side, js: [f"{label} " + " / ".join(j.upper() for j in js)] + [
        " / ".join(f(pj[f"{side}_{j}"].num(m), 2) for j in js) for m in METHODS]
    upper, lower = ["j1", "j2", "j3", "j4"], ["j5", "j6", "j7"]
    rows = [row("left", "left", upper), row("left", "left", lower),
            row("right", "right", upper), row("right", "right", lower),
            ["head pan / tilt"] + [" / ".join(f(pj[h].num(m), 2) for h in ["head_pan", "head_tilt"]) for m in METHODS]]
    vals = lambda js, m: [pj[f"{s}_{j}"].num(m) for s in ["left", "right"] for j in js]
    head = lambda m: [pj[h].num(m) for h in ["head_pan", "head_tilt"]]
    return (table(["joint"] + METHODS, rows)
            + f"\n\nJ1-J4: dense {span(vals(upper, 'dense'), 2)} deg, tracked {span(vals(upper, 'tracked'), 2)} deg; "
            f"the head: dense {span(head('dense'), 2)}, tracked {span(head('tracked'), 2)}; "
            f"J5-J7: dense {span(vals(lower, 'dense'), 2)}, tracked {span(vals(lower, 'tracked'), 2)} "
            f"(left J5: encoders {f(pj['left_j5'].num('encoders'), 2)}, tracked {f(pj['left_j5'].num('tracked'), 2)}).")


def panda_camera(R):
    r = R("precision_panda.json")
    sm, pj = r["summary"], r["per_joint_deg"]
    seqs = list(r["sequences"])
    n = len(seqs)
    med = lambda m, k: sm[m].num(k)
    cam_t = {m: med(m, "camera_translation_mm_median_of_sequences") for m in METHODS}
    cam_r = {m: med(m, "camera_rotation_deg_median_of_sequences") for m in METHODS}
    joint = lambda js, m: " / ".join(f(pj[f"panda_joint{j}"].num(m), 2) for j in js)
    rows = [
        ["arm angles, deg"] + [f(med(m, "arm_angles_deg_median_of_sequences"), 2) for m in METHODS] + [""],
        ["all joint positions, cm"] + [f(med(m, "all_position_m_median_of_sequences") * 100, 1) for m in METHODS] + [""],
        ["sequences with arm angles worse than the encoders"]
        + ["" if m == "encoders" else str(sm[m].num("sequences_worse_than_encoders")) for m in METHODS] + ["0"],
        ["camera pose, mm"] + [f(cam_t[m], 1) for m in METHODS] + [f"5 (tracked): {verdict(cam_t['tracked'] <= 5)}"],
        ["camera pose, deg"] + [f(cam_r[m], 2) for m in METHODS] + [f"0.3 (tracked): {verdict(cam_r['tracked'] <= 0.3)}"],
        ["joint1 / 2 / 3 / 4, deg"] + [joint([1, 2, 3, 4], m) for m in METHODS] + [""],
        ["joint5 / 6 / 7, deg"] + [joint([5, 6, 7], m) for m in METHODS] + [""],
    ]
    better = sum(1 for s in seqs if s["arm_angles_deg"].num("tracked") < s["arm_angles_deg"].num("encoders"))
    worse_dense = [s for s in seqs if s["arm_angles_deg"].num("dense") > s["arm_angles_deg"].num("encoders")]
    dense_text = "; ".join(f"seed {s.num('seed')}: {f(s['arm_angles_deg'].num('dense'), 2)} vs "
                           f"{f(s['arm_angles_deg'].num('encoders'), 2)} deg" for s in worse_dense)
    return (precision_machine(r)
            + table(["", "encoders", "votes", "dense", "tracked", "goal"], rows)
            + f"\n\nThe tracked arm is better than the encoders on {better} of {n} sequences (median "
            f"{f(med('tracked', 'arm_angles_deg_median_of_sequences'), 2)} against "
            f"{f(med('encoders', 'arm_angles_deg_median_of_sequences'), 2)} deg), its joint positions in the "
            f"camera frame {f(med('tracked', 'all_position_m_median_of_sequences') * 1000, 1)} mm off "
            f"(the encoders with the recorded camera pose: {f(med('encoders', 'all_position_m_median_of_sequences') * 1000, 1)} mm). "
            f"Per frame the dense fit is worse than the encoders on {len(worse_dense)} of {n}"
            + (f" ({dense_text})" if worse_dense else "")
            + f". The tracked camera: rotation {f(cam_r['encoders'], 2)} -> {f(cam_r['tracked'], 2)} deg, "
            f"translation {f(cam_t['encoders'], 1)} -> {f(cam_t['tracked'], 1)} mm (medians of the sequences).")


def occluded_summary(R):
    r = R("precision_occluded.json")
    sm, pj = r["summary"], r["per_joint_deg"]
    seqs = list(r["sequences"])
    n = len(seqs)
    arm = {m: sm[m].num("arm_angles_deg_median_of_sequences") for m in METHODS}
    wr = {m: sm[m].num("wrist_position_m_median_of_sequences") * 100 for m in METHODS}
    strong = {"encoders": False, "votes": False, "dense": False, "tracked": True}
    rows = [
        ["arm angles"] + [bold(f"{f(arm[m], 2)} deg", strong[m]) for m in METHODS] + ["no worse than the encoders"],
        ["wrist position"] + [bold(f"{f(wr[m], 1)} cm", strong[m]) for m in METHODS] + [""],
        ["sequences with arm angles worse than the encoders"] + [worse_cell(sm, m, n, False) for m in METHODS]
        + [f"0: {verdict(sm['tracked'].num('sequences_worse_than_encoders') == 0)}"],
    ]
    hand = ["left_j5", "left_j6", "left_j7"]
    heads = ["head_pan", "head_tilt"]
    js = lambda names, m: " / ".join(f(pj[j].num(m), 2) for j in names)
    worse_joints = [j for j in pj if pj[j].num("tracked") > pj[j].num("encoders")]
    rejected = [s.num("dense_rejected_fraction") * 100 for s in seqs]
    return (table(["median of the sequences"] + METHODS + ["goal"], rows)
            + f"\n\nPer joint, tracked against the encoders (degrees): left J5 / J6 / J7 (the hand holding "
            f"the object) **{js(hand, 'tracked')}** against {js(hand, 'encoders')}; head pan / tilt "
            f"{js(heads, 'tracked')} against {js(heads, 'encoders')}; the rest in results/precision_occluded.json "
            f"(tracked worse than the encoders: {', '.join(j.replace('_j', ' J') for j in worse_joints) or 'none'}). "
            f"The fit's own check rejected the dense fit on {span(rejected, 0)} % of the frames.")


# ---------------------------------------------------------------------------------------------
# benches/README.md: the pipeline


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


TRANSPORT_ROWS = [
    ("iceoryx2, polling receiver", "iceoryx2", "poll", False, False, False, True),
    ("iceoryx2, polling receiver, sender and receiver pinned to their cores", "iceoryx2", "poll", True, False, False, False),
    ("Unix socket + bincode, polling receiver", "UDS+bincode", "poll", False, False, False, False),
    None,  # the ratio row
    ("iceoryx2, receiver asleep on a listener", "iceoryx2", "listener", False, False, False, False),
    ("iceoryx2, receiver asleep in a WaitSet", "iceoryx2", "waitset", False, False, False, False),
    ("iceoryx2, spin before block, sender and receiver pinned to their cores", "iceoryx2", "spin+block", True, False, False, False),
    ("iceoryx2, listener, idle CPUs held polling (PM QoS 0 us)", "iceoryx2", "listener", False, True, False, False),
    ("iceoryx2, WaitSet, idle CPUs held polling (PM QoS 0 us)", "iceoryx2", "waitset", False, True, False, False),
    ("iceoryx2, listener, CPUs held polling, both sides SCHED_FIFO 10", "iceoryx2", "listener", False, True, True, "p99"),
    ("iceoryx2, WaitSet, CPUs held polling, both sides SCHED_FIFO 10 (the stages' set-up)", "iceoryx2", "waitset", False, True, True, "p99"),
    ("Unix socket, blocking read", "UDS+bincode", "blocking read", False, False, False, False),
]


def transport(R):
    t = R("transport.json")
    frame = [r for r in t["results"] if r.num("bytes") == 614400]

    def find(transport_, mode, pinned, awake, rt):
        for r in frame:
            if (r.text("transport"), r.text("mode"), r["pinned"], r["cpus_awake"], r["realtime"]) == (
                    transport_, mode, pinned, awake, rt):
                return r
        raise ResultError(f"{t.file}: no 614400-byte result for {transport_} {mode} (pinned {pinned}, "
                          f"cpus_awake {awake}, realtime {rt}) in 'results'")

    v = t["verdict"]["poll_614k"]
    rows, found = [], {}
    for spec in TRANSPORT_ROWS:
        if spec is None:
            rows.append(["ratio (unpinned)", f"{v.num('ratio_p50'):.0f}x", f"{v.num('ratio_p99'):.0f}x"])
            continue
        label, tr, mode, pinned, awake, rt, strong = spec
        r = find(tr, mode, pinned, awake, rt)
        found[label] = r
        rows.append([label, bold(us(r.num("p50_us")), strong is True), bold(us(r.num("p99_us")), bool(strong))])
    m = t["machine"]
    poll = found["iceoryx2, polling receiver"]
    pinned = found["iceoryx2, polling receiver, sender and receiver pinned to their cores"]
    ws = found["iceoryx2, WaitSet, CPUs held polling, both sides SCHED_FIFO 10 (the stages' set-up)"]
    lo, hi = sorted([v.num("ratio_p50"), v.num("ratio_p99")])
    return (f"Machine: {cpu_name(m.text('cpu_model'))}, {m.num('nproc')} CPUs, kernel {m.text('kernel')}; "
            f"{utc_date(t.text('date_utc'))}.\n\n"
            + table(["614 400 B (one 640 x 480 depth frame)", "p50", "p99"], rows)
            + f"\n\nPolling, iceoryx2 is {lo:.0f}-{hi:.0f}x faster than the copy (goal 20x: "
            f"{verdict(lo >= 20)}); against the 10 us p99 goal it reaches {us(pinned.num('p99_us'))} pinned "
            f"and {us(poll.num('p99_us'))} unpinned. Woken by an event, in the set-up the stages run in "
            f"(idle CPUs held polling and real-time scheduling) the p99 to a WaitSet is {us(ws.num('p99_us'))}: "
            f"the 50 us goal is {verdict(ws.num('p99_us') <= 50)}.")


# ---------------------------------------------------------------------------------------------
# benches/README.md: robustness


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


# ---------------------------------------------------------------------------------------------
# benches/README.md: live on a ROS 2 graph


def dds(R):
    d = R("dds.json")
    fg, goals, st = d["figures"], d["goals"], d["setup"]
    hop, e2e, shm = fg["dds_hop_ms"], fg["end_to_end_ms"], fg["shm_capture_time_to_pose_ms"]
    g_hop, g_e2e, g_lost = goals["dds_hop_p99_ms"], goals["end_to_end_p99_over_shm_ms"], goals["images_lost"]

    def row(label, key, strong=False):
        s = fg[key]
        return [label, ms(s.num("p50")), bold(ms(s.num("p99")), strong), ms(s.num("max"))]

    rows = [
        row("**DDS hop**: the peer's write of the image to the capture stage's publish of its frame into "
            "shared memory", "dds_hop_ms", True),
        row("the same hop from the return of the peer's write", "dds_hop_from_write_return_ms"),
        row("the same hop from the image's stamp (the frame's send began: 5 joint readings and the camera "
            "info go first)", "dds_hop_from_stamp_ms"),
        row("**end to end**: the image's stamp to its `/armpose/joint_states` at the peer", "end_to_end_ms", True),
        row("**the shared-memory path**: the frame's capture time (the image's stamp) to the kinematics "
            "stage's publish", "shm_capture_time_to_pose_ms", True),
        row("of which the pipeline alone: the capture stage's publish to the kinematics stage's",
            "shm_capture_publish_to_pose_ms"),
        row("the bridge's hop: the kinematics stage's publish to the peer's receipt", "bridge_hop_ms"),
    ]
    cs = fg.get("capture_status")
    why = ("" if cs is None else
           f" (the capture stage counted {cs.num('replaced_by_a_newer_frame')} replaced by a newer image before "
           f"they were published, {cs.num('images_that_made_no_frame')} that made no frame)")
    sk = fg["skipped_in_shared_memory"]
    late, n_late = fg["bridge_hop_of_those_ms"], fg.num("poses_after_the_next_image")
    late_text = ("No pose was published after the next image's write had begun." if not n_late else
                 f"{n_late} poses were published after the next image's write had begun (their frame took "
                 f"longer than the camera's period, so the next frame's stages ran beside the bridge); the "
                 f"bridge's hop for those: p50 {ms(late.num('p50'))}, max {ms(late.num('max'))}.")
    load = list(d["load_before"])
    m = d["machine"]
    return (f"Machine: {cpu_name(m.text('cpu'))}, {m.num('cores')} cores; {utc_date(d.text('date_utc'))}; 1-minute "
            f"load {f(load[0], 2)} before the run; `net.core.rmem_max` {d.num('net_core_rmem_max') // 1024} KiB.\n\n"
            + table([f"{thousands(st.num('images'))} images, {st.text('image')} at {st.num('rate_hz'):g} Hz "
                     f"(latencies over {thousands(fg.num('latency_images'))}: the first {fg.num('warmup_s'):g} s "
                     f"left out)", "p50", "p99", "max"], rows)
            + f"\n\nImages sent {thousands(fg.num('images_sent'))}, frames the capture stage published "
            f"{thousands(fg.num('frames_published'))}: {fg.num('images_lost')} lost on loopback{why}. Poses the peer "
            f"received: {thousands(fg.num('poses_received_by_peer'))} (skipped by the stages c / v / k: "
            f"{sk.num('classify')} / {sk.num('vote')} / {sk.num('kinematics')}). The goals: DDS hop p99 at most "
            f"{ms(g_hop.num('goal'))}: {verdict(g_hop['met'])} ({ms(g_hop.num('measured'))}); end-to-end p99 within "
            f"{ms(g_e2e.num('goal'))} of the shared-memory path's: {verdict(g_e2e['met'])} ({ms(e2e.num('p99'))} "
            f"against {ms(shm.num('p99'))}: {g_e2e.num('measured'):+.1f} ms); {g_lost.num('goal')} images lost on "
            f"loopback: {verdict(g_lost['met'])} ({g_lost.num('measured')}). " + late_text)


# ---------------------------------------------------------------------------------------------

BLOCKS = {
    "what-it-reaches": ("README.md", what_it_reaches),
    "render-speed": ("benches/README.md", render_speed),
    "render-accuracy": ("benches/README.md", render_accuracy),
    "render-kernels": ("benches/README.md", render_kernels),
    "shipped-forest": ("benches/README.md", shipped_forest),
    "paper": ("benches/README.md", paper_table),
    "panda-eval": ("benches/README.md", panda_eval),
    "inference-speed": ("benches/README.md", inference_speed),
    "sklearn": ("benches/README.md", sklearn),
    "precision-sequences": ("benches/README.md", precision_sequences("precision.json")),
    "precision-summary": ("benches/README.md", precision_summary),
    "precision-joints": ("benches/README.md", precision_joints),
    "panda-camera": ("benches/README.md", panda_camera),
    "occluded-sequences": ("benches/README.md", precision_sequences("precision_occluded.json")),
    "occluded-summary": ("benches/README.md", occluded_summary),
    "pipeline": ("benches/README.md", pipeline),
    "transport": ("benches/README.md", transport),
    "dds": ("benches/README.md", dds),
    "fuzz": ("benches/README.md", fuzz),
    "soak": ("benches/README.md", soak),
}
FILES = ["README.md", "benches/README.md"]


def blocks_of(path, lines):
    """[(name, first content line, end line)] of a file's marked blocks; raises on bad markers."""
    out, open_at = [], None
    for i, line in enumerate(lines):
        o, c = OPEN.match(line), CLOSE.match(line)
        if o:
            if open_at is not None:
                raise ValueError(f"{path}:{i + 1}: table:{o.group(1)} opens inside table:{open_at[0]} "
                                 f"(opened on line {open_at[1] + 1})")
            open_at = (o.group(1), i)
        elif c:
            if open_at is None or open_at[0] != c.group(1):
                raise ValueError(f"{path}:{i + 1}: /table:{c.group(1)} closes "
                                 + (f"table:{open_at[0]}" if open_at else "no open block"))
            out.append((open_at[0], open_at[1] + 1, i))
            open_at = None
        elif line.lstrip().startswith(("<!-- table:", "<!-- /table:")):
            raise ValueError(f"{path}:{i + 1}: a marker must be a line of its own: {line.strip()!r}")
    if open_at is not None:
        raise ValueError(f"{path}:{open_at[1] + 1}: table:{open_at[0]} is never closed")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true",
                    help="rewrite nothing; exit 1 with a diff when a block is not what the results give")
    ap.add_argument("--results", default=RESULTS, help="the folder of result files (default benches/results)")
    args = ap.parse_args()
    R = Results(args.results)
    errors, differ, new_text = [], [], {}
    seen = {}
    for rel in FILES:
        path = os.path.join(ROOT, rel)
        with open(path) as fh:
            lines = fh.read().split("\n")
        try:
            found = blocks_of(rel, lines)
        except ValueError as e:
            errors.append(str(e))
            continue
        out, last = [], 0
        for name, start, end in found:
            out += lines[last:start]
            last = end
            if name not in BLOCKS:
                errors.append(f"{rel}:{start}: table:{name} names no generator (benches/tables.py knows: "
                              f"{', '.join(BLOCKS)})")
                out += lines[start:end]
                continue
            if BLOCKS[name][0] != rel:
                errors.append(f"{rel}:{start}: table:{name} belongs in {BLOCKS[name][0]}")
            if name in seen:
                errors.append(f"{rel}:{start}: table:{name} appears twice (also {seen[name]})")
            seen[name] = f"{rel}:{start}"
            try:
                body = ["", *BLOCKS[name][1](R).split("\n"), ""]
            except ResultError as e:
                errors.append(f"table:{name}: {e}")
                out += lines[start:end]
                continue
            old = lines[start:end]
            if old != body:
                differ.append(name)
                if args.check:
                    sys.stdout.writelines(difflib.unified_diff(
                        [l + "\n" for l in old], [l + "\n" for l in body],
                        f"{rel} (table:{name}, as written)", f"{rel} (table:{name}, from the results)", n=0))
            out += body
        out += lines[last:]
        new_text[rel] = "\n".join(out)
    for name, (rel, _) in BLOCKS.items():
        if name not in seen:
            errors.append(f"{rel}: no block table:{name} (add '<!-- table:{name} -->' and "
                          f"'<!-- /table:{name} -->' lines where it goes)")
    for e in errors:
        print(f"error: {e}", file=sys.stderr)
    if errors:
        return 1
    if args.check:
        if differ:
            print(f"{len(differ)} block(s) differ from benches/results: {', '.join(differ)}; "
                  f"run `python3 benches/tables.py`", file=sys.stderr)
            return 1
        return 0
    for rel, text in new_text.items():
        path = os.path.join(ROOT, rel)
        with open(path) as fh:
            if fh.read() == text:
                continue
        with open(path, "w") as fh:
            fh.write(text)
        names = [n for n in differ if BLOCKS[n][0] == rel]
        print(f"wrote {rel} ({', '.join(names)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
