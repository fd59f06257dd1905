"""benches/README.md: rendering (render_vs_pybullet*.json, kernels.json)."""

import json

from .common import ResultError, bold, f, machine_line, ms, table, thousands, utc_date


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
