"""README.md: the table of what it reaches (from pipeline, kernels, forest, precision and paper results)."""

from .common import METHODS, f, ms, table
from .paper import paper_summary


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
