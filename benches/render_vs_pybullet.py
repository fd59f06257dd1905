#!/usr/bin/env python3
"""Our renderer against pybullet's CPU renderer (ER_TINY_RENDERER) on the Panda: speed, or accuracy.

Speed (the default mode): the same Panda frame, same URDF (models/franka_panda), same joint
values, same camera pose, same 640 x 480 pinhole intrinsics (f = 580 px), one thread each, in one
run. Needs `pip install pybullet`.
    python3 benches/render_vs_pybullet.py [FRAMES]
writes benches/results/render_vs_pybullet.json and prints a table.

Accuracy: random joint configurations x a few camera poses, our ideal depth (`render-panda depth`)
against pybullet's depth buffer, per frame: the robot mask's IoU and the median |depth difference|
over the pixels both see. Needs `pip install pybullet numpy`.
    python3 benches/render_vs_pybullet.py accuracy [--configs 24] [--seed 17]
writes benches/results/render_vs_pybullet_accuracy.json and prints a summary. The goal is IoU >= 0.995
on every frame and a median |difference| <= 1 mm on every frame.
"""
import json
import math
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PANDA = os.environ.get("ARMPOSE_PANDA_URDF", os.path.join(ROOT, "..", "shared", "robots", "franka_panda", "panda.urdf"))
# Must match benches/lib.rs.
JOINTS = {"panda_joint1": 0.3, "panda_joint2": -0.4, "panda_joint3": 0.2, "panda_joint4": -2.0, "panda_joint5": 0.1,
          "panda_joint6": 1.7, "panda_joint7": 0.8, "panda_finger_joint1": 0.03, "panda_finger_joint2": 0.03}
EYE, TARGET, UP = [1.4, 0.6, 0.9], [0.0, 0.0, 0.45], [0.0, 0.0, 1.0]
W, H, F = 640, 480, 580.0


def pybullet_ms(frames):
    import pybullet as p
    p.connect(p.DIRECT)
    body = p.loadURDF(os.path.abspath(PANDA), useFixedBase=True)
    for j in range(p.getNumJoints(body)):
        name = p.getJointInfo(body, j)[1].decode()
        if name in JOINTS:
            p.resetJointState(body, j, JOINTS[name])
    view = p.computeViewMatrix(EYE, TARGET, UP)
    fov_y = math.degrees(2 * math.atan(H / 2 / F))
    proj = p.computeProjectionMatrixFOV(fov_y, W / H, 0.05, 10.0)
    times, robot_pixels = [], 0
    for i in range(frames + 3):
        t = time.perf_counter()
        img = p.getCameraImage(W, H, view, proj, renderer=p.ER_TINY_RENDERER, flags=p.ER_NO_SEGMENTATION_MASK)
        dt = (time.perf_counter() - t) * 1e3
        if i >= 3:
            times.append(dt)
        depth = img[3]
        robot_pixels = sum(1 for d in (depth if isinstance(depth, (list, tuple)) else depth.flatten()) if d < 0.9999)
    p.disconnect()
    times.sort()
    return {"renderer": "pybullet ER_TINY_RENDERER (RGB + depth)", "threads": 1, "frames": frames,
            "median_ms": times[len(times) // 2], "min_ms": times[0], "robot_pixels": robot_pixels}


def ours(frames):
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "armpose-benches", "--bin", "render-panda"], cwd=ROOT, check=True)
    out = subprocess.run([os.path.join(ROOT, "target", "release", "render-panda"), str(frames)], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out)


# ---------------------------------------------------------------------------------------------
# Accuracy mode.
#
# Conventions. Our camera is optical (x right, y down, z forward) and pixel (u, v) sees the ray
# ((u - cx) / fx, (v - cy) / fy, 1): pixel centres at integer image coordinates. Our depth is z
# along the optical axis. pybullet takes OpenGL matrices (camera x right, y up, looking along -z;
# column-major lists). Its TinyRenderer maps NDC to window coordinates with x_w = (x_ndc + 1) W / 2
# and samples the pixel at integer (x_w, y_w) (not at + 0.5 as OpenGL does), then flips the image
# vertically, so returned row r is window row H - 1 - r. The projection below is built so that its
# pixel (u, v) sees exactly our ray: x_ndc = 2u/W - 1 and y_ndc = 2(H - 1 - v)/H - 1. (A symmetric
# computeProjectionMatrixFOV frustum would put the optical axis one row off for cy = 240; the script
# checks the alignment by also scoring shifted images.) pybullet returns depth as an OpenGL-style
# [0, 1] buffer; z = far near / (far - (far - near) d) linearises it, and that is already the
# distance along the view axis (eye -z), the same quantity as our z, not the ray length.

NEAR, FAR = 0.05, 10.0  # our rasteriser clips at 0.05 m


def look_at_optical(eye, target, up):
    """4 x 4 pose (base <- optical) of a camera at eye looking at target, y down."""
    import numpy as np
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2], t[:3, 3] = x, y, z, eye
    return t


def gl_view(pose_optical):
    """Column-major OpenGL view matrix for an optical-frame pose."""
    import numpy as np
    gl_from_optical = np.diag([1.0, -1.0, -1.0, 1.0])
    view = np.linalg.inv(pose_optical @ gl_from_optical)
    return [float(v) for v in view.T.flatten()]


def gl_projection(w, h, fx, fy, cx, cy, near, far, matched=True):
    """Column-major projection; `matched`: TinyRenderer's pixel (u, v) sees our ray (see above)."""
    import numpy as np
    if matched:
        c0 = 1.0 - 2.0 * cx / w
        c1 = (2.0 * cy + 2.0 - h) / h
    else:  # the symmetric frustum of computeProjectionMatrixFOV
        c0 = c1 = 0.0
    m = np.array([[2 * fx / w, 0, c0, 0], [0, 2 * fy / h, c1, 0],
                  [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)], [0, 0, -1, 0]])
    return [float(v) for v in m.T.flatten()]


def boundary(mask):
    """Pixels whose 3 x 3 neighbourhood holds both robot and background (the silhouette band)."""
    import numpy as np
    pad = np.pad(mask, 1, mode="edge")
    h, w = mask.shape
    n = [pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
    return np.any(n, axis=0) & ~np.all(n, axis=0)


def score(ours, mask_pb, z_pb):
    import numpy as np
    mask_ours = ours > 0
    both = mask_ours & mask_pb
    union = mask_ours | mask_pb
    xor = mask_ours ^ mask_pb
    dz = np.abs(ours[both].astype(np.float64) - z_pb[both]) * 1e3
    edge = boundary(mask_ours) | boundary(mask_pb)
    return {
        "iou": float(both.sum() / max(union.sum(), 1)),
        "pixels_ours": int(mask_ours.sum()), "pixels_pybullet": int(mask_pb.sum()), "pixels_both": int(both.sum()),
        "only_ours": int((mask_ours & ~mask_pb).sum()), "only_pybullet": int((mask_pb & ~mask_ours).sum()),
        "mismatch_off_silhouette": int((xor & ~edge).sum()),
        "median_abs_dz_mm": float(np.median(dz)) if dz.size else None,
        "p95_abs_dz_mm": float(np.percentile(dz, 95)) if dz.size else None,
        "mean_abs_dz_mm": float(dz.mean()) if dz.size else None,
        "frac_dz_over_5mm": float((dz > 5).mean()) if dz.size else None,
        "frac_dz_over_5mm_off_silhouette": float((dz[~edge[both]] > 5).mean()) if dz.size else None,
    }


def shifted(a, dx, dy, fill):
    import numpy as np
    out = np.full_like(a, fill)
    h, w = a.shape
    out[max(dy, 0):h + min(dy, 0), max(dx, 0):w + min(dx, 0)] = a[max(-dy, 0):h + min(-dy, 0), max(-dx, 0):w + min(-dx, 0)]
    return out


def accuracy(argv):
    import argparse
    import tempfile
    import numpy as np
    import pybullet as p

    ap = argparse.ArgumentParser(prog="render_vs_pybullet.py accuracy")
    ap.add_argument("--configs", type=int, default=24, help="random joint configurations")
    ap.add_argument("--seed", type=int, default=17)
    ap.add_argument("--out", default=os.path.join(ROOT, "benches", "results", "render_vs_pybullet_accuracy.json"))
    args = ap.parse_args(argv)

    # Cameras: eye, target; up is +z. 1.5-2.6 m from the robot, four sides, three heights.
    cameras = [([1.4, 0.6, 0.9], [0.0, 0.0, 0.45]), ([-1.3, 1.4, 1.2], [0.0, 0.0, 0.4]),
               ([0.4, -2.0, 0.5], [0.0, 0.0, 0.5]), ([1.8, -1.0, 1.7], [0.1, 0.0, 0.35])]
    poses = [look_at_optical(e, t, [0, 0, 1]) for e, t in cameras]

    p.connect(p.DIRECT)
    body = p.loadURDF(os.path.abspath(PANDA), useFixedBase=True)
    joints = {}
    for j in range(p.getNumJoints(body)):
        info = p.getJointInfo(body, j)
        if info[2] != p.JOINT_FIXED:
            joints[info[1].decode()] = (j, info[8], info[9])
    rng = np.random.default_rng(args.seed)
    configs = []
    for _ in range(args.configs):
        q = {}
        for name, (_, lo, hi) in joints.items():
            if name == "panda_finger_joint2":
                continue
            q[name] = float(rng.uniform(lo + 0.02, hi - 0.02))
        q["panda_finger_joint2"] = q["panda_finger_joint1"]  # the mimic joint
        configs.append(q)
    frames = [(ci, k) for ci in range(len(configs)) for k in range(len(poses))]

    # Our depth for every frame.
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "armpose-benches", "--bin", "render-panda"], cwd=ROOT,
                   check=True)
    with tempfile.TemporaryDirectory() as tmp:
        req = os.path.join(tmp, "requests.json")
        with open(req, "w") as f:
            json.dump([{"joints": configs[ci], "camera_pose": poses[k].tolist()} for ci, k in frames], f)
        npy = os.path.join(tmp, "ours.npy")
        info = json.loads(subprocess.run([os.path.join(ROOT, "target", "release", "render-panda"), "depth", req, npy],
                                         cwd=ROOT, check=True, capture_output=True, text=True).stdout)
        ours = np.load(npy)
    w, h, fx, fy, cx, cy = (info[k] for k in ("width", "height", "fx", "fy", "cx", "cy"))
    assert (w, h, fx, fy, cx, cy) == (W, H, F, F, 320.0, 240.0), info
    assert abs(info["near_m"] - NEAR) < 1e-12, info

    def render_pb(q, pose, matched=True):
        for name, v in q.items():
            p.resetJointState(body, joints[name][0], v)
        img = p.getCameraImage(w, h, gl_view(pose), gl_projection(w, h, fx, fy, cx, cy, NEAR, FAR, matched),
                               renderer=p.ER_TINY_RENDERER)
        d = np.reshape(np.asarray(img[3], dtype=np.float64), (h, w))
        seg = np.reshape(np.asarray(img[4]), (h, w))
        z = FAR * NEAR / (FAR - (FAR - NEAR) * d)
        return seg == body, z

    def run():
        rows = []
        for i, (ci, k) in enumerate(frames):
            mask, z = render_pb(configs[ci], poses[k])
            r = {"frame": i, "config": ci, "camera": k}
            r.update(score(ours[i], mask, z))
            rows.append(r)
        return rows

    def summary(rows):
        ious = [r["iou"] for r in rows]
        meds = [r["median_abs_dz_mm"] for r in rows]
        return {"frames": len(rows), "iou_min": min(ious), "iou_median": float(np.median(ious)),
                "median_abs_dz_mm_max": max(meds), "median_abs_dz_mm_median": float(np.median(meds)),
                "p95_abs_dz_mm_max": max(r["p95_abs_dz_mm"] for r in rows),
                "mismatch_off_silhouette_max": max(r["mismatch_off_silhouette"] for r in rows),
                "pixels_ours_min": min(r["pixels_ours"] for r in rows),
                "goal_met": min(ious) >= 0.995 and max(meds) <= 1.0}

    # TinyRenderer culls back faces (pybullet 3.2.7 ignores VISUAL_SHAPE_DOUBLE_SIDED there); ours is
    # double-sided. On closed, outward-wound meshes that changes nothing; a hole or an inward face
    # would show as robot pixels only we see away from the silhouette ("mismatch_off_silhouette").
    rows = run()
    # Alignment check on the first 4 configurations (every camera): the best integer shift of
    # pybullet's mask against ours, with our projection and with the symmetric FOV frustum.
    shifts = {}
    for matched in (True, False):
        acc = {}
        for i, (ci, k) in enumerate(frames[:4 * len(poses)]):
            mask, _ = render_pb(configs[ci], poses[k], matched)
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    m = shifted(mask, dx, dy, False)
                    o = ours[i] > 0
                    acc.setdefault((dx, dy), []).append((o & m).sum() / max((o | m).sum(), 1))
        best = max(acc, key=lambda s: np.mean(acc[s]))
        shifts["matched" if matched else "symmetric_fov"] = {
            "best_shift_dx_dy": list(best), "iou_mean_at_best": float(np.mean(acc[best])),
            "iou_mean_unshifted": float(np.mean(acc[(0, 0)]))}
    p.disconnect()

    lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    model = next((l.split(":", 1)[1].strip() for l in lscpu.splitlines() if l.startswith("Model name")), "?")
    result = {
        "command": " ".join(["python3 benches/render_vs_pybullet.py accuracy"] + argv),
        "machine": model, "cpus": os.cpu_count(), "pybullet_api": p.getAPIVersion(),
        "camera": {"width": w, "height": h, "fx": fx, "fy": fy, "cx": cx, "cy": cy, "near_m": NEAR, "far_m": FAR},
        "cameras_eye_target": cameras, "configs": configs, "seed": args.seed, "triangles": info["triangles"],
        "summary": summary(rows), "frames": rows,
        "alignment_check": shifts,
    }
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    s = result["summary"]
    print(f"frames {s['frames']}: mask IoU min {s['iou_min']:.4f}, median {s['iou_median']:.4f}; "
          f"median |dz| per frame: max {s['median_abs_dz_mm_max']:.4f} mm, median {s['median_abs_dz_mm_median']:.4f} mm; "
          f"p95 |dz| max {s['p95_abs_dz_mm_max']:.4f} mm; off-silhouette mismatches max {s['mismatch_off_silhouette_max']}; "
          f"goal (IoU >= 0.995, median <= 1 mm on every frame) {'met' if s['goal_met'] else 'NOT met'}")
    print("alignment:", json.dumps(shifts))
    print("wrote", args.out)


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "accuracy":
        return accuracy(sys.argv[2:])
    frames = int(sys.argv[1]) if len(sys.argv) > 1 else 50
    a = ours(frames)
    b = pybullet_ms(frames)
    ratio = b["median_ms"] / a["median_ms"]
    result = {"armpose": a, "pybullet": b, "speedup_median": ratio, "machine": os.uname().nodename,
              "cpus": os.cpu_count()}
    os.makedirs(os.path.join(ROOT, "benches", "results"), exist_ok=True)
    with open(os.path.join(ROOT, "benches", "results", "render_vs_pybullet.json"), "w") as f:
        json.dump(result, f, indent=2)
    print(f"{'renderer':45s} {'median ms':>10s} {'min ms':>8s} {'robot px':>9s}")
    for r in (a, b):
        print(f"{r['renderer']:45s} {r['median_ms']:10.2f} {r['min_ms']:8.2f} {r['robot_pixels']:9d}")
    print(f"armpose is {ratio:.1f}x faster than pybullet per frame (median, one thread each)")


if __name__ == "__main__":
    main()
