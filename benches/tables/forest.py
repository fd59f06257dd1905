"""benches/README.md: the forest (eval_*.json, kernels.json, forest_vs_sklearn.json)."""

from .common import ResultError, bold, f, machine_line, ms, table, thousands, utc_date, verdict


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
