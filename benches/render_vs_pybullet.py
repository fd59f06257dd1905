#!/usr/bin/env python3
"""Our renderer against pybullet's CPU renderer (ER_TINY_RENDERER) on the same Panda frame.

Same URDF (shared/robots/franka_panda), same joint values, same camera pose, same 640 x 480
pinhole intrinsics (f = 580 px), one thread each, in one run. Needs `pip install pybullet`.
Run from the repository root:  python3 benches/render_vs_pybullet.py [FRAMES]
Writes benches/results/render_vs_pybullet.json and prints a table.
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


def main():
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
