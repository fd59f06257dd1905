#!/usr/bin/env python3
"""Soak benchmark: the default service set at 30 Hz for a long time, with a pose consumer and a
depth consumer attached, while downstream stages (classify, vote, kinematics) are killed with
SIGKILL at random every 20-60 s. Reports each process's RSS after the first minute and at the end,
the restarts survived, the source's ticks without a frame ready (frames it could not send on
time, from its status line), the depth sequence gaps a newest-frame consumer saw, and the longest
gap between poses (overall and after each kill).

Usage: python3 benches/soak.py [--minutes 30] [--out benches/results/soak.json]
(builds the release binaries first; makes a 300-frame replay dataset in $TMPDIR once).
"""

import argparse
import json
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "armpose")
STAGES = ["capture", "classify", "vote", "kinematics"]
KILLED = ["classify", "vote", "kinematics"]


def rss_kib(pid):
    """The process's resident set, KiB (None once it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


class Lines:
    """Reads a process's stream line by line on a thread, with each line's arrival time."""

    def __init__(self, stream, keep=None):
        self.lines = []
        self.lock = threading.Lock()
        self.keep = keep
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream):
        for raw in stream:
            line = raw.decode("utf-8", "replace").rstrip("\n")
            t = time.monotonic()
            if self.keep is None or self.keep(line):
                with self.lock:
                    self.lines.append((t, line))

    def snapshot(self):
        with self.lock:
            return list(self.lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--kill-every", type=float, nargs=2, default=[20.0, 60.0], metavar=("MIN", "MAX"))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=os.path.join(ROOT, "benches", "results", "soak.json"))
    args = ap.parse_args()
    random.seed(args.seed)
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "armpose"], cwd=ROOT, check=True)
    work = os.path.join(tempfile.gettempdir(), "armpose-soak")
    data = os.path.join(work, "replay300")
    if not os.path.isfile(os.path.join(data, "manifest.json")):
        os.makedirs(work, exist_ok=True)
        subprocess.run([BIN, "synth", "--frames", "300", "--fps", "30", "--seed", "5",
                        "--overwrite", "--out", data], check=True)
    ns = f"soak{os.getpid()}"
    with open(os.path.join(ROOT, "models", "pipeline.toml")) as f:
        text = f.read()
    text = re.sub(r'(?m)^namespace = .*$', f'namespace = "{ns}"', text)
    text = re.sub(r'(?ms)^\[source\].*?(?=^\[)', (
        f'[source]\nkind = "replay"\ndata = "{data}"\nrate_hz = 30.0\nloop = true\n\n'), text)
    cfg = os.path.join(work, "soak.toml")
    with open(cfg, "w") as f:
        f.write(text)

    pose = subprocess.Popen([BIN, "echo", "pose", "--namespace", ns], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL)
    depth = subprocess.Popen([BIN, "echo", "depth", "--namespace", ns], stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL)
    up = subprocess.Popen([BIN, "up", "--config", cfg], stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE)
    poses = Lines(pose.stdout, lambda l: l.startswith("pose seq "))
    depths = Lines(depth.stdout, lambda l: l.startswith("depth seq "))
    log = Lines(up.stderr)
    started = re.compile(r"started (\w+) \(pid (\d+)\)")

    def pids():
        current = {}
        for _, line in log.snapshot():
            m = started.search(line)
            if m:
                current[m.group(1)] = int(m.group(2))
        return current

    t0 = time.monotonic()
    end = t0 + args.minutes * 60.0
    rss_start = None
    kills = []
    next_kill = t0 + 60.0 + random.uniform(*args.kill_every)
    try:
        while time.monotonic() < end:
            time.sleep(0.5)
            now = time.monotonic()
            if up.poll() is not None:
                raise SystemExit(f"the launcher ended with {up.returncode}")
            if rss_start is None and now - t0 >= 60.0:
                rss_start = {**{s: rss_kib(p) for s, p in pids().items()}, "launcher": rss_kib(up.pid)}
            if now >= next_kill:
                stage = random.choice(KILLED)
                pid = pids().get(stage)
                if pid:
                    os.kill(pid, signal.SIGKILL)
                    kills.append({"at_s": round(now - t0, 1), "stage": stage, "pid": pid, "t": now})
                    print(f"[{now - t0:7.1f} s] killed {stage} (pid {pid})", flush=True)
                next_kill = now + random.uniform(*args.kill_every)
        rss_end = {**{s: rss_kib(p) for s, p in pids().items()}, "launcher": rss_kib(up.pid)}
        for p in (pose, depth):
            rss_end[f"echo {'pose' if p is pose else 'depth'}"] = rss_kib(p.pid)
    finally:
        up.send_signal(signal.SIGTERM)
        try:
            up.wait(timeout=20)
        except subprocess.TimeoutExpired:
            up.kill()
        for p in (pose, depth):
            p.send_signal(signal.SIGTERM)
            p.wait(timeout=10)

    times = [t for t, _ in poses.snapshot() if t >= t0 + 60.0]
    gaps = [b - a for a, b in zip(times, times[1:])]
    for k in kills:
        after = [t for t in times if t > k["t"]]
        before = [t for t in times if t <= k["t"]]
        k["pose_gap_s"] = round(after[0] - before[-1], 3) if after and before else None
        del k["t"]
    seqs = [int(line.split()[2]) for _, line in depths.snapshot()]
    # `echo depth` takes the newest frame on each wake, so a gap may be its own skip.
    gaps_seen = sum(b - a - 1 for a, b in zip(seqs, seqs[1:]) if b > a + 1)
    late = [int(m.group(1)) for _, l in log.snapshot()
            for m in [re.search(r"(\d+) ticks without a frame ready", l)] if m]
    restarts = {s: sum(1 for _, l in log.snapshot() if f"started {s} (pid" in l) - 1 for s in STAGES}
    growth = {}
    for name, start in (rss_start or {}).items():
        if start and rss_end.get(name):
            growth[name] = round(100.0 * (rss_end[name] - start) / start, 1)
    report = {
        "minutes": args.minutes,
        "poses": len(times),
        "poses_per_s": round(len(times) / max(1e-9, (times[-1] - times[0])), 2) if len(times) > 1 else 0,
        "kills": kills,
        "restarts": restarts,
        "longest_pose_gap_s": round(max(gaps), 3) if gaps else None,
        "longest_gap_after_a_kill_s": max((k["pose_gap_s"] or 0) for k in kills) if kills else None,
        "capture_ticks_without_a_frame": late[-1] if late else None,
        "depth_seq_gaps_seen_by_echo": gaps_seen,
        "depth_frames_seen": len(seqs),
        "rss_kib_after_1_min": rss_start,
        "rss_kib_at_end": rss_end,
        "rss_growth_pct": growth,
        "note": "RSS of a restarted stage is its new process's; capture and the launcher run throughout",
    }
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(report, f, indent=2)
    print(json.dumps({k: report[k] for k in ("poses", "restarts", "longest_pose_gap_s",
                                              "longest_gap_after_a_kill_s",
                                              "capture_ticks_without_a_frame",
                                              "depth_seq_gaps_seen_by_echo", "rss_growth_pct")},
                     indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
