#!/usr/bin/env python3
"""Soak benchmark: the default service set at 30 Hz for a long time, with a pose consumer and a
depth consumer attached, while downstream stages (classify, vote, kinematics) are killed with
SIGKILL at random every 20-60 s. Reports each process's RSS after the first minute and at the end,
its RSS growth within its own life (a killed stage restarts as a new process, so each process is
measured from shortly after its start to just before its kill, or to the end), the restarts
survived, the source's ticks without a frame ready (frames it could not send on
time, from its status line), the depth sequence gaps a newest-frame consumer saw, and the longest
gap between poses (overall and after each kill).

Usage: python3 benches/soak.py [--minutes 30] [--out benches/results/soak.json]
(builds the release binaries first; makes a 300-frame replay dataset in $TMPDIR once).
"""

import argparse
import datetime
import json
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "armpose")
STAGES = ["capture", "classify", "vote", "kinematics"]
KILLED = ["classify", "vote", "kinematics"]
# A process's RSS growth is measured from its first sample at least RSS_SETTLE_S after it appeared
# (start-up loads are done by then) to its last sample, taken just before its kill or at the end;
# a life shorter than RSS_MIN_LIFE_S between those two samples is listed but not summarised.
RSS_SETTLE_S = 10.0
RSS_MIN_LIFE_S = 60.0


def machine():
    """The CPU model and the number of CPUs, as /proc/cpuinfo and os.cpu_count() give them."""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((l.split(":", 1)[1].strip() for l in f if l.startswith("model name")), "unknown CPU")
    except OSError:
        cpu = "unknown CPU"
    return f"{cpu}, {os.cpu_count()} CPUs"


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


def observe(lives, name, pid, rss, now):
    """Records one RSS sample of process `pid` (running as `name`) in `lives`, keyed by pid."""
    life = lives.setdefault(pid, {"name": name, "pid": pid, "seen": now, "first": None, "last": None})
    if rss is None:
        return
    if life["first"] is None and now - life["seen"] >= RSS_SETTLE_S:
        life["first"] = (now, rss)
    if life["first"] is not None:
        life["last"] = (now, rss)


def growth_within_lives(lives, t0, killed_pids, settle_s=RSS_SETTLE_S, min_life_s=RSS_MIN_LIFE_S):
    """Each process's RSS growth over its own life, and per name the summary of its lives.

    `lives` is what observe() recorded; `killed_pids` the pids the soak killed. Returns
    (per-life rows, {name: {"processes", "measured", "median", "max"}}), growth in percent; a name
    without a life of at least `min_life_s` has median and max None.
    """
    rows, by_name = [], {}
    for life in sorted(lives.values(), key=lambda l: l["seen"]):
        first, last = life["first"], life["last"]
        row = {"name": life["name"], "pid": life["pid"], "seen_at_s": round(life["seen"] - t0, 1),
               "ended": "killed" if life["pid"] in killed_pids else "ran to the end"}
        entry = by_name.setdefault(life["name"], {"processes": 0, "growth": []})
        entry["processes"] += 1
        if first is None or last is None:
            row.update({"rss_kib_first": None, "rss_kib_last": None, "measured_s": 0.0, "growth_pct": None})
        else:
            span = last[0] - first[0]
            pct = round(100.0 * (last[1] - first[1]) / first[1], 1) if first[1] else None
            row.update({"rss_kib_first": first[1], "rss_kib_last": last[1], "measured_s": round(span, 1),
                        "growth_pct": pct})
            if span >= min_life_s and pct is not None:
                entry["growth"].append(pct)
        rows.append(row)
    summary = {name: {"processes": e["processes"], "measured": len(e["growth"]),
                      "median": round(statistics.median(e["growth"]), 1) if e["growth"] else None,
                      "max": max(e["growth"]) if e["growth"] else None}
               for name, e in by_name.items()}
    return rows, summary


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
    lives = {}
    next_kill = t0 + 60.0 + random.uniform(*args.kill_every)

    def sample(now):
        """Every process's RSS now, as observe() keeps it, by name."""
        named = {**pids(), "launcher": up.pid, "echo pose": pose.pid, "echo depth": depth.pid}
        out = {}
        for name, pid in named.items():
            out[name] = rss_kib(pid)
            observe(lives, name, pid, out[name], now)
        return out

    try:
        while time.monotonic() < end:
            time.sleep(0.5)
            now = time.monotonic()
            if up.poll() is not None:
                raise SystemExit(f"the launcher ended with {up.returncode}")
            rss_now = sample(now)
            if rss_start is None and now - t0 >= 60.0:
                rss_start = {s: v for s, v in rss_now.items() if not s.startswith("echo")}
            if now >= next_kill:
                stage = random.choice(KILLED)
                pid = pids().get(stage)
                if pid:
                    # The life's last sample: its RSS just before the kill.
                    observe(lives, stage, pid, rss_kib(pid), time.monotonic())
                    os.kill(pid, signal.SIGKILL)
                    kills.append({"at_s": round(now - t0, 1), "stage": stage, "pid": pid, "t": now})
                    print(f"[{now - t0:7.1f} s] killed {stage} (pid {pid})", flush=True)
                next_kill = now + random.uniform(*args.kill_every)
        rss_end = sample(time.monotonic())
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
    lives_rows, growth = growth_within_lives(lives, t0, {k["pid"] for k in kills})
    report = {
        "machine": machine(),
        "date_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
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
        "rss_settle_s": RSS_SETTLE_S,
        "rss_min_life_s": RSS_MIN_LIFE_S,
        "rss_growth_within_process_pct": growth,
        "rss_process_lives": lives_rows,
        "note": ("rss_kib_after_1_min and rss_kib_at_end of a restarted stage belong to different "
                 "processes; rss_growth_within_process_pct compares each process with itself, from "
                 "rss_settle_s after it appeared to just before its kill (or the end), over the lives "
                 "measured for at least rss_min_life_s: their median and largest growth per name"),
    }
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(report, f, indent=2)
    print(json.dumps({k: report[k] for k in ("poses", "restarts", "longest_pose_gap_s",
                                              "longest_gap_after_a_kill_s",
                                              "capture_ticks_without_a_frame",
                                              "depth_seq_gaps_seen_by_echo",
                                              "rss_growth_within_process_pct")},
                     indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
