"""benches/README.md: the pose correction, benches/precision.sh (precision*.json)."""

from .common import METHODS, bold, f, span, table, verdict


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
