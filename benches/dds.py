#!/usr/bin/env python3
"""DDS benchmark: the service set live on a ROS 2 graph, against a Cyclone DDS peer
(tests/python/dds_peer.py) that plays a camera driver and an arm driver at 30 Hz and takes the
corrected pose back from /armpose/joint_states. Measures, in one run:

  1. the DDS hop of a 640 x 480 16UC1 image: from the start of the peer's write of it to the
     capture stage's publish of its frame into shared memory (the depth header's trace), matched
     by the image's stamp, which the frame keeps as its capture time (also from the stamp itself,
     and from the return of the peer's write);
  2. end to end: from the image's stamp (the peer stamps each image with the wall clock as the
     frame's send begins, --stamp-now: its joint readings, camera info, then the image) to the
     peer's receipt of its /armpose/joint_states, beside the shared-memory path's latency in the
     same run (the pose's trace: the frame's capture time, which is the image's stamp, to the
     kinematics stage's publish; and the capture stage's publish to the kinematics stage's);
  3. images lost on loopback: images sent against frames the capture stage published, with the
     stage's own counts of images replaced by a newer one and of images that made no frame.

Run by `bash benches/dds.sh`, which builds the binaries and runs this inside a network namespace
of its own (loopback only, unicast only: nothing leaves the machine); this script refuses to run
where an interface other than loopback is up. Writes benches/results/dds.json.

    python3 benches/dds.py [--frames 300] [--passes 6] [--rate 30] [--out FILE] [--max-load 1.5]

Frames in shared memory are read with the iceoryx2 package (pip install iceoryx2==0.10.0) through
services/examples/python/armpose_messages.py; the peer needs cyclonedds and mcap-ros2-support.
"""

import argparse
import ctypes
import datetime
import json
import os
import platform
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "armpose")
PEER = os.path.join(ROOT, "tests", "python", "dds_peer.py")
sys.path.insert(0, os.path.join(ROOT, "services", "examples", "python"))
import armpose_messages as msg  # noqa: E402

CAPTURE, KINEMATICS = msg.STAGES.index("capture"), msg.STAGES.index("kinematics")

# Cyclone DDS on loopback, unicast only: the tests' configuration (tests/src/netns.rs).
CYCLONEDDS_URI = (
    '<CycloneDDS><Domain id="any"><General><Interfaces>'
    '<NetworkInterface address="127.0.0.1"/></Interfaces><AllowMulticast>false</AllowMulticast>'
    '<MaxMessageSize>65500B</MaxMessageSize></General><Internal><SocketReceiveBufferSize '
    'min="default" max="4MB"/></Internal><Discovery><ParticipantIndex>auto</ParticipantIndex>'
    '<MaxAutoParticipantIndex>11</MaxAutoParticipantIndex><Peers><Peer address="127.0.0.1"/>'
    '</Peers></Discovery></Domain></CycloneDDS>'
)

# The goals this benchmark reports against.
GOAL_HOP_P99_MS = 5.0
GOAL_E2E_OVER_SHM_P99_MS = 5.0
GOAL_LOST = 0


def quantile(values, q):
    """The q-quantile, interpolated between the closest ranks (armpose_metrics::stats' convention,
    numpy's default)."""
    v = sorted(values)
    if not v:
        return None
    rank = q * (len(v) - 1)
    lo, hi = int(rank), min(int(rank) + 1, len(v) - 1)
    return v[lo] + (rank - lo) * (v[hi] - v[lo])


def summary_ms(values_ns):
    """p50, p99, max and count of nanosecond values, in milliseconds."""
    ms = [v / 1e6 for v in values_ns]
    r = lambda x: None if x is None else round(x, 3)
    return {"n": len(ms), "p50": r(quantile(ms, 0.5)), "p99": r(quantile(ms, 0.99)),
            "max": r(max(ms)) if ms else None}


def machine():
    """The CPU model (/proc/cpuinfo), the CPUs this process may use, kernel and memory."""
    def field(path, key):
        try:
            with open(path) as f:
                return next((l.split(":", 1)[1].strip() for l in f if l.startswith(key)), "")
        except OSError:
            return ""
    mem = field("/proc/meminfo", "MemTotal").split()
    return {"cpu": field("/proc/cpuinfo", "model name") or "unknown CPU",
            "cores": len(os.sched_getaffinity(0)),
            "kernel": platform.release(),
            "memory_gib": round(int(mem[0]) / 1024 / 1024, 1) if mem else None}


def loadavg():
    with open("/proc/loadavg") as f:
        return [float(x) for x in f.read().split()[:3]]


def sysctl(name):
    try:
        with open("/proc/sys/" + name.replace(".", "/")) as f:
            return int(f.read().split()[0])
    except (OSError, ValueError):
        return None


def interfaces():
    """The network interfaces of this process's network namespace."""
    with open("/proc/net/dev") as f:
        return [l.split(":", 1)[0].strip() for l in f.readlines()[2:]]


def run(cmd, **kw):
    print("+ " + " ".join(cmd), file=sys.stderr, flush=True)
    subprocess.run(cmd, check=True, **kw)


def sequence(work, frames, fps, seed):
    """A held-out sequence of the default robot with biased encoders, as `armpose export` writes
    it: made once per (frames, fps, seed) in `work`."""
    name = f"seq{frames}_{fps:g}hz_seed{seed}"
    ds, mcap = os.path.join(work, name), os.path.join(work, name + ".mcap")
    if not os.path.isfile(mcap):
        os.makedirs(work, exist_ok=True)
        run([BIN, "synth", "--frames", str(frames), "--fps", f"{fps:g}", "--seed", str(seed),
             "--encoder-bias-deg", "3", "--overwrite", "--out", ds])
        if os.path.exists(mcap + ".part"):
            os.remove(mcap + ".part")
        run([BIN, "export", "--data", ds, "--out", mcap + ".part"])
        os.rename(mcap + ".part", mcap)
    return mcap


def config(work, ns):
    """The committed default set (models/pipeline.toml: its stages, threads, scheduling) with the
    live ROS 2 source and the bridge, on loopback."""
    with open(os.path.join(ROOT, "models", "pipeline.toml")) as f:
        text = f.read()
    text = re.sub(r'(?m)^namespace = .*$', f'namespace = "{ns}"', text)
    text = re.sub(r'(?ms)^\[source\].*?(?=^\[)', '[source]\nkind = "ros2"\n\n', text)
    text += '\n[ros2]\ninterfaces = ["127.0.0.1"]\npublish = true\n'
    path = os.path.join(work, f"{ns}.toml")
    with open(path, "w") as f:
        f.write(text)
    return path


class Shm(threading.Thread):
    """Reads the depth and pose topics from shared memory (iceoryx2): per frame, its header's
    capture time, sequence number and per-stage trace."""

    def __init__(self, ns):
        super().__init__(daemon=True)
        self.ns, self.depth, self.poses = ns, [], []
        self.stop, self.ready, self.error = threading.Event(), threading.Event(), None

    def run(self):
        try:
            import iceoryx2 as iox2
            node = msg.create_node("armpose-bench-dds")
            depth = msg.open_topic(node, self.ns, msg.DEPTH, iox2.Slice[ctypes.c_uint16], msg.DepthHeader)
            depth_sub = depth.subscriber_builder().buffer_size(msg.DEPTH.buffer).create()
            pose = msg.open_topic(node, self.ns, msg.POSE, msg.Pose)
            pose_sub = pose.subscriber_builder().buffer_size(msg.POSE.buffer).create()
        except Exception as e:  # iceoryx2's errors are plain exception classes
            self.error = f"{type(e).__name__}: {e}"
            self.ready.set()
            return
        self.ready.set()
        h, p = msg.DepthHeader(), msg.Pose()
        while not self.stop.is_set():
            got = False
            while (s := depth_sub.receive()) is not None:
                ctypes.memmove(ctypes.byref(h), s.user_header_ptr, ctypes.sizeof(h))
                s.delete()
                m = h.meta
                self.depth.append({"seq": m.seq, "capture_time_ns": m.capture_time_ns,
                                   "received_ns": list(m.trace.received_ns),
                                   "published_ns": list(m.trace.published_ns),
                                   "size": [h.width, h.height]})
                got = True
            while (s := pose_sub.receive()) is not None:
                ctypes.memmove(ctypes.byref(p), s.payload_ptr, ctypes.sizeof(p))
                s.delete()
                m = p.meta
                self.poses.append({"seq": m.seq, "capture_time_ns": m.capture_time_ns,
                                   "received_ns": list(m.trace.received_ns),
                                   "published_ns": list(m.trace.published_ns),
                                   "skipped": list(m.skipped), "status": p.status})
                got = True
            if not got:
                time.sleep(0.003)


class Log(threading.Thread):
    """A process's stderr, kept line by line (and copied to a file)."""

    def __init__(self, stream, path):
        super().__init__(daemon=True)
        self.stream, self.path, self.lines = stream, path, []

    def run(self):
        with open(self.path, "w") as f:
            for raw in self.stream:
                line = raw.decode("utf-8", "replace").rstrip("\n")
                self.lines.append(line)
                f.write(line + "\n")
                f.flush()


def read_jsonl(path):
    try:
        with open(path) as f:
            return [json.loads(l) for l in f if l.strip()]
    except FileNotFoundError:
        return []


def wait_for_quiet(max_load, wait_s):
    """Waits until the 1-minute load average is below `max_load` (at most `wait_s`); the load."""
    t0 = time.monotonic()
    said = 0.0
    while True:
        load = loadavg()
        if load[0] < max_load:
            return load, True
        if time.monotonic() - t0 >= wait_s:
            return load, False
        if time.monotonic() - said >= 60:
            print(f"dds: load {load[0]:.2f} >= {max_load}: waiting for a quiet machine", file=sys.stderr,
                  flush=True)
            said = time.monotonic()
        time.sleep(5)


def capture_counts(lines):
    """The capture stage's last status counts: frames replaced by a newer one, images that made no
    frame (None when no status line came)."""
    pat = re.compile(r"(\d+) frames replaced by a newer one before they were published, (\d+) images that "
                     r"made no frame")
    last = None
    for l in lines:
        m = pat.search(l)
        if m:
            last = (int(m.group(1)), int(m.group(2)))
    return last


def bridge_dropped(lines):
    pat = re.compile(r"(\d+) messages dropped in the last")
    return sum(int(m.group(1)) for l in lines if (m := pat.search(l)))


def analyse(sent, depth, poses, received, warmup_s):
    """The figures of one run, from what the peer sent and received and what shared memory held.
    Latencies leave out the images of the first `warmup_s` (the set's start: the classify stage
    compiles its forest for the camera at the first frame); the counts take every image."""
    all_stamps = {s["stamp_ns"]: s for s in sent}
    first = sent[0]["sent_ns"]
    stamps = {t: s for t, s in all_stamps.items() if s["sent_ns"] - first >= warmup_s * 1e9}
    depth_by = {d["capture_time_ns"]: d for d in depth if d["capture_time_ns"] in stamps}
    pose_by = {p["capture_time_ns"]: p for p in poses if p["capture_time_ns"] in stamps}
    got = {}
    for r in received:
        if r.get("topic") == "/armpose/joint_states" and r["stamp_ns"] in stamps:
            got.setdefault(r["stamp_ns"], r["received_ns"])
    # 1. The DDS hop: the start of the peer's write of the image to the capture stage's publish
    # of its frame into shared memory; also from the image's stamp (the frame's send began: its
    # joint readings and camera info go first) and from the return of the peer's write.
    hop = [d["published_ns"][CAPTURE] - stamps[t]["write_ns"] for t, d in depth_by.items()]
    hop_from_stamp = [d["published_ns"][CAPTURE] - t for t, d in depth_by.items()]
    hop_from_return = [d["published_ns"][CAPTURE] - stamps[t]["sent_ns"] for t, d in depth_by.items()]
    peer_before = [s["write_ns"] - s["stamp_ns"] for s in stamps.values()]
    peer_write = [s["sent_ns"] - s["write_ns"] for s in stamps.values()]
    # 2. End to end against the shared-memory path, per pose (frames with both).
    both = [t for t in pose_by if t in got]
    e2e = [got[t] - t for t in both]
    shm = [pose_by[t]["published_ns"][KINEMATICS] - t for t in both]
    pipeline = [pose_by[t]["published_ns"][KINEMATICS] - pose_by[t]["received_ns"][CAPTURE] for t in both]
    bridge = [got[t] - pose_by[t]["published_ns"][KINEMATICS] for t in both]
    # Poses published after the next image's write began: the next frame's stages then run
    # beside the bridge.
    order = sorted(all_stamps)
    following = {a: all_stamps[b]["write_ns"] for a, b in zip(order, order[1:])}
    late = [t for t in both if t in following and pose_by[t]["published_ns"][KINEMATICS] > following[t]]
    late_bridge = [got[t] - pose_by[t]["published_ns"][KINEMATICS] for t in late]
    # 3. Images sent against frames published: the capture stage numbers every frame it publishes
    # (0, 1, ...), so the frames of this run are its sequence numbers' span; the observer here
    # may miss a depth frame (a 2-sample buffer), never a pose (16) or a sequence number.
    seqs = [d["seq"] for d in depth if d["capture_time_ns"] in all_stamps] + \
           [p["seq"] for p in poses if p["capture_time_ns"] in all_stamps]
    published = (max(seqs) - min(seqs) + 1) if seqs else 0
    seen = {d["capture_time_ns"] for d in depth} | {p["capture_time_ns"] for p in poses}
    unseen = [i for i, s in enumerate(sent) if s["stamp_ns"] not in seen]
    return {
        "warmup_s": warmup_s,
        "latency_images": len(stamps),
        "images_sent": len(sent),
        "frames_published": published,
        "frames_seen_in_shared_memory": len(seen & set(all_stamps)),
        "images_not_seen_in_shared_memory": unseen[:50],
        "depth_frames_seen": len(depth_by),
        "poses_in_shared_memory": len(pose_by),
        "poses_received_by_peer": len({r["stamp_ns"] for r in received
                                       if r.get("topic") == "/armpose/joint_states" and r["stamp_ns"] in all_stamps}),
        "images_lost": len(sent) - published,
        "dds_hop_ms": summary_ms(hop),
        "dds_hop_from_stamp_ms": summary_ms(hop_from_stamp),
        "dds_hop_from_write_return_ms": summary_ms(hop_from_return),
        "peer_stamp_to_image_write_ms": summary_ms(peer_before),
        "peer_image_write_ms": summary_ms(peer_write),
        "end_to_end_ms": summary_ms(e2e),
        "shm_capture_time_to_pose_ms": summary_ms(shm),
        "shm_capture_publish_to_pose_ms": summary_ms(pipeline),
        "bridge_hop_ms": summary_ms(bridge),
        "poses_after_the_next_image": len(late),
        "bridge_hop_of_those_ms": summary_ms(late_bridge),
        # Frames each stage skipped (it works on the newest), as the last pose of the run counts them.
        "skipped_in_shared_memory": {st: max((p["skipped"][i] for p in poses if p["capture_time_ns"] in all_stamps),
                                             default=0) for i, st in enumerate(msg.STAGES)},
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="images in the recording (default %(default)s)")
    ap.add_argument("--passes", type=int, default=6, help="times the peer plays them (default %(default)s)")
    ap.add_argument("--rate", type=float, default=30.0, help="images per second (default %(default)s)")
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--out", default=os.path.join(ROOT, "benches", "results", "dds.json"))
    ap.add_argument("--work", default=os.path.join(tempfile.gettempdir(), "armpose-dds"))
    ap.add_argument("--max-load", type=float, default=1.5,
                    help="wait until the 1-minute load average is below this before the run")
    ap.add_argument("--load-wait", type=float, default=1800.0, help="seconds to wait for it at most")
    ap.add_argument("--warmup", type=float, default=1.0,
                    help="seconds of images at the start left out of the latencies (default %(default)s)")
    ap.add_argument("--command", help="the command, as the JSON names it (default: bash benches/dds.sh and "
                                      "the options given)")
    args = ap.parse_args()
    if args.command is None:
        args.command = " ".join(["bash benches/dds.sh"] + sys.argv[1:])
    others = [i for i in interfaces() if i != "lo"]
    if others:
        sys.exit(f"dds: this network namespace has {', '.join(others)} besides loopback: run "
                 "`bash benches/dds.sh`, which makes one of its own")
    subprocess.run(["ip", "link", "set", "lo", "up"], check=False)
    for tool in ["iceoryx2", "cyclonedds", "mcap_ros2"]:
        try:
            __import__(tool)
        except ImportError:
            sys.exit(f"dds: needs the Python package {tool} (pip install iceoryx2==0.10.0 cyclonedds==11.0.1 "
                     "mcap==1.6.0 mcap-ros2-support==0.6.0)")
    mcap = sequence(args.work, args.frames, args.rate, args.seed)
    ns = f"dds{os.getpid()}"
    cfg = config(args.work, ns)
    env = dict(os.environ, CYCLONEDDS_URI=CYCLONEDDS_URI)
    env.pop("ROS_DOMAIN_ID", None)

    load_before, quiet = wait_for_quiet(args.max_load, args.load_wait)
    if not quiet:
        sys.exit(f"dds: the load stayed at {load_before[0]:.2f} (>= {args.max_load}) for {args.load_wait:g} s: "
                 "not measuring on a busy machine")
    print(f"dds: load {' '.join(f'{x:.2f}' for x in load_before)}; starting", file=sys.stderr, flush=True)
    started = datetime.datetime.now(datetime.timezone.utc)

    shm = Shm(ns)
    shm.start()
    shm.ready.wait(30)
    if shm.error:
        sys.exit(f"dds: cannot open the shared-memory topics of {ns}: {shm.error}")
    sent_path = os.path.join(args.work, f"{ns}.sent.jsonl")
    got_path = os.path.join(args.work, f"{ns}.received.jsonl")
    seconds = args.frames * args.passes / args.rate
    listener = subprocess.Popen(
        [sys.executable, PEER, "listen", got_path, "--topic", "/armpose/joint_states",
         "--seconds", f"{seconds + 120:.0f}", "--idle", "6"], env=env, stderr=subprocess.PIPE)
    listen_log = Log(listener.stderr, os.path.join(args.work, f"{ns}.listen.log"))
    listen_log.start()
    up = subprocess.Popen([BIN, "up", "--config", cfg], env=env, stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE)
    up_log = Log(up.stderr, os.path.join(args.work, f"{ns}.up.log"))
    up_log.start()
    load_during = []
    try:
        drive = subprocess.Popen(
            [sys.executable, PEER, "drive", mcap, "--rate", f"{args.rate:g}", "--encoding", "16UC1",
             "--joint-factor", "5", "--stamp-now", "--passes", str(args.passes), "--settle", "5",
             "--sent", sent_path], env=env, stderr=subprocess.PIPE)
        drive_log = Log(drive.stderr, os.path.join(args.work, f"{ns}.drive.log"))
        drive_log.start()
        while drive.poll() is None:
            time.sleep(5)
            if any("images at" in l for l in drive_log.lines):
                load_during.append(loadavg()[0])
            if up.poll() is not None:
                drive.kill()
                sys.exit(f"dds: the set ended ({up.returncode}); its log: {up_log.path}")
        if drive.returncode != 0:
            sys.exit(f"dds: the driver peer failed ({drive.returncode}): {' / '.join(drive_log.lines[-5:])}")
        listener.wait(timeout=seconds + 180)
        # One more capture status line after the last image (status_every is 5 s).
        time.sleep(6)
    finally:
        for p in (listener, up):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in (listener, up):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
        shm.stop.set()
        shm.join(5)
    load_after = loadavg()

    sent, received = read_jsonl(sent_path), read_jsonl(got_path)
    if not sent:
        sys.exit(f"dds: the peer wrote no send times ({sent_path})")
    with open(os.path.join(args.work, f"{ns}.shm.json"), "w") as f:
        json.dump({"depth": shm.depth, "poses": shm.poses}, f)
    figures = analyse(sent, shm.depth, shm.poses, received, args.warmup)
    counts = capture_counts(up_log.lines)
    figures["capture_status"] = None if counts is None else {
        "replaced_by_a_newer_frame": counts[0], "images_that_made_no_frame": counts[1]}
    figures["bridge_messages_dropped"] = bridge_dropped(up_log.lines)
    figures["restarts"] = sum(1 for l in up_log.lines if "; restarting in" in l)
    sizes = {tuple(d["size"]) for d in shm.depth}
    hop99 = figures["dds_hop_ms"]["p99"]
    e2e99, shm99 = figures["end_to_end_ms"]["p99"], figures["shm_capture_time_to_pose_ms"]["p99"]
    result = {
        "machine": machine(),
        "date_utc": started.strftime("%Y-%m-%dT%H:%M:%SZ"),
        "command": args.command,
        "load_before": load_before,
        "load_during_max": max(load_during) if load_during else None,
        "load_after": load_after,
        "max_load": args.max_load,
        "net_core_rmem_max": sysctl("net.core.rmem_max"),
        "setup": {
            "images": args.frames * args.passes,
            "recording": f"armpose synth --frames {args.frames} --fps {args.rate:g} --seed {args.seed} "
                         "--encoder-bias-deg 3, armpose export",
            "passes": args.passes,
            "rate_hz": args.rate,
            "image": "640 x 480 16UC1" if sizes == {(640, 480)} else f"{sorted(sizes)} 16UC1",
            "peer": "tests/python/dds_peer.py (Cyclone DDS, reliable, keep last 5): drive --stamp-now "
                    "--joint-factor 5; listen /armpose/joint_states (polls every 2 ms)",
            "set": "models/pipeline.toml's stages and scheduling, [source] kind = \"ros2\", "
                   "[ros2] interfaces = [\"127.0.0.1\"], publish = true",
            "network": "a network namespace of its own, loopback only, unicast only",
        },
        "figures": figures,
        "goals": {
            "dds_hop_p99_ms": {"goal": GOAL_HOP_P99_MS, "measured": hop99,
                               "met": hop99 is not None and hop99 <= GOAL_HOP_P99_MS},
            "end_to_end_p99_over_shm_ms": {
                "goal": GOAL_E2E_OVER_SHM_P99_MS,
                "measured": None if e2e99 is None or shm99 is None else round(e2e99 - shm99, 3),
                "met": e2e99 is not None and shm99 is not None and e2e99 - shm99 <= GOAL_E2E_OVER_SHM_P99_MS},
            "images_lost": {"goal": GOAL_LOST, "measured": figures["images_lost"],
                            "met": figures["images_lost"] <= GOAL_LOST},
        },
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
        f.write("\n")
    print(json.dumps({"figures": figures, "goals": result["goals"]}, indent=2))
    print(f"wrote {os.path.relpath(args.out, ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()
