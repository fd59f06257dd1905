#!/usr/bin/env python3
"""An external source for the armpose pipeline, in Python: what a real robot's camera driver and
joint driver do, played from an armpose dataset directory.

Per frame it publishes, on ``<namespace>/encoders``, an EncoderReading (the actuated joints in the
robot's URDF order) and then, on ``<namespace>/depth``, the depth image (a ``[u16]`` slice of
millimetres with a DepthHeader), both stamped with the same wall-clock time, and notifies each
topic's event service after sending so that the stages wake up.

    python3 publish_dataset.py --data DIR [--namespace NS] [--rate HZ] [--frames N] [--loop]

The joint order: an EncoderReading carries values, not names, in the order of the robot's
actuated joints (the URDF's non-fixed, non-mimic joints in file order). The dataset names its
encoders, so the order comes from the robot's URDF: ``--robot`` (a URDF, an armpose.toml or a
directory holding either), else the manifest's ``robot.source`` (resolved against the working
directory, the dataset directory and the repository holding this script), or from
``--joint-order FILE`` (one joint name a line; ``#`` starts a comment).

PNG decoding uses Pillow when it is installed and the standard library (zlib) otherwise
(``--decoder`` chooses).
"""

import argparse
import ctypes
import json
import os
import signal
import struct
import sys
import time
import xml.etree.ElementTree as ET
import zlib
from array import array
from pathlib import Path

import armpose_messages as msg

REPO_ROOT = Path(__file__).resolve().parents[3]


# The termination signals that arrived. The handler only records them (raising from a signal
# handler while the iceoryx2 library is inside a call confuses the binding); the loop checks.
stop_requests: list = []


def _stop(signum, _frame):
    stop_requests.append(signal.Signals(signum).name)


def sleep_unless_stopped(seconds: float) -> None:
    """Sleeps, in short steps so that a termination request ends the wait promptly."""
    end = time.monotonic() + seconds
    while not stop_requests:
        left = end - time.monotonic()
        if left <= 0:
            break
        time.sleep(min(left, 0.1))


class UsageError(Exception):
    """A problem with the inputs, reported as one clear line."""


# ---------------------------------------------------------------------------------------------
# PNG: 16-bit grayscale depth images


def decode_png_stdlib(data: bytes, path: Path) -> tuple:
    """Decodes a 16-bit grayscale, non-interlaced PNG with zlib only; returns (width, height,
    array('H') of native-endian samples)."""
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise UsageError(f"{path}: not a PNG file")
    pos, idat, header = 8, [], None
    while pos + 8 <= len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    if header is None:
        raise UsageError(f"{path}: PNG without IHDR")
    width, height, bit_depth, color, _compression, _filter, interlace = header
    if bit_depth != 16 or color != 0 or interlace != 0:
        raise UsageError(
            f"{path}: expected a 16-bit grayscale non-interlaced PNG, found bit depth "
            f"{bit_depth}, colour type {color}, interlace {interlace}"
        )
    raw = zlib.decompress(b"".join(idat))
    bpp, stride = 2, width * 2
    if len(raw) != height * (stride + 1):
        raise UsageError(f"{path}: image data of {len(raw)} bytes, expected {height * (stride + 1)}")
    out = bytearray(height * stride)
    prev = bytearray(stride)
    for y in range(height):
        start = y * (stride + 1)
        ftype = raw[start]
        line = bytearray(raw[start + 1 : start + 1 + stride])
        if ftype == 0:
            pass
        elif ftype == 1:  # Sub
            for i in range(bpp, stride):
                line[i] = (line[i] + line[i - bpp]) & 0xFF
        elif ftype == 2:  # Up
            line = bytearray((u + p) & 0xFF for u, p in zip(line, prev))
        elif ftype == 3:  # Average
            for i in range(stride):
                left = line[i - bpp] if i >= bpp else 0
                line[i] = (line[i] + ((left + prev[i]) >> 1)) & 0xFF
        elif ftype == 4:  # Paeth
            for i in range(stride):
                a = line[i - bpp] if i >= bpp else 0
                b = prev[i]
                c = prev[i - bpp] if i >= bpp else 0
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                if pa <= pb and pa <= pc:
                    pred = a
                elif pb <= pc:
                    pred = b
                else:
                    pred = c
                line[i] = (line[i] + pred) & 0xFF
        else:
            raise UsageError(f"{path}: unknown PNG filter type {ftype} in row {y}")
        out[y * stride : (y + 1) * stride] = line
        prev = line
    samples = array("H")
    samples.frombytes(bytes(out))
    if sys.byteorder == "little":
        samples.byteswap()  # PNG samples are big-endian
    return width, height, samples


def decode_png_pillow(path: Path) -> tuple:
    """Decodes a 16-bit grayscale PNG with Pillow; same result as decode_png_stdlib."""
    from PIL import Image

    with Image.open(path) as im:
        im.load()
        width, height = im.size
        if im.mode in ("I;16", "I;16L", "I;16B"):
            samples = array("H")
            samples.frombytes(im.tobytes())
            if (im.mode == "I;16B") == (sys.byteorder == "little"):
                samples.byteswap()
        elif im.mode == "I":  # older Pillow: 32-bit integers
            samples = array("H", (v & 0xFFFF for v in im.getdata()))
        else:
            raise UsageError(f"{path}: expected a 16-bit grayscale PNG, Pillow reads mode {im.mode}")
    return width, height, samples


def make_decoder(choice: str):
    if choice in ("auto", "pillow"):
        try:
            import PIL.Image  # noqa: F401

            return "pillow", decode_png_pillow
        except ImportError:
            if choice == "pillow":
                raise UsageError("--decoder pillow: Pillow is not installed (pip install pillow)")
    return "stdlib", lambda p: decode_png_stdlib(p.read_bytes(), p)


# ---------------------------------------------------------------------------------------------
# The robot's actuated-joint order


def urdf_of(path: Path) -> Path:
    """The URDF behind a robot path: a .urdf file, an armpose.toml naming one, or a directory."""
    if path.is_dir():
        desc = path / "armpose.toml"
        if desc.is_file():
            return urdf_of(desc)
        urdfs = sorted(path.glob("*.urdf"))
        if len(urdfs) != 1:
            raise UsageError(f"{path}: expected one .urdf file or an armpose.toml in it")
        return urdfs[0]
    if path.suffix == ".toml":
        import tomllib

        with open(path, "rb") as f:
            desc = tomllib.load(f)
        if "urdf" not in desc:
            raise UsageError(f"{path}: no `urdf = \"...\"` in the robot description")
        return (path.parent / desc["urdf"]).resolve()
    return path


def resolve_robot_source(source: str, data_dir: Path) -> Path:
    """The manifest's robot.source as an existing path."""
    p = Path(source)
    candidates = [p] if p.is_absolute() else [Path.cwd() / p, data_dir / p, REPO_ROOT / p]
    for c in candidates:
        if c.exists():
            return c
    raise UsageError(
        f"the manifest's robot.source {source!r} is not found (looked in "
        f"{', '.join(str(c) for c in candidates)}); pass --robot URDF or --joint-order FILE"
    )


def actuated_joints_of_urdf(urdf: Path) -> list:
    """The URDF's actuated joints: non-fixed joints without <mimic>, in file order (the order
    of Rust's Robot::actuated and of every joint array in the messages)."""
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as e:
        raise UsageError(f"reading the URDF {urdf}: {e}")
    return [
        j.get("name")
        for j in root.findall("joint")
        if j.get("type") != "fixed" and j.find("mimic") is None
    ]


def read_joint_order(path: Path) -> list:
    names = []
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            names.append(line)
    return names


# ---------------------------------------------------------------------------------------------


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, type=Path, help="the armpose dataset directory")
    ap.add_argument(
        "--namespace",
        default=os.environ.get("ARMPOSE_NAMESPACE", msg.DEFAULT_NAMESPACE),
        help="the pipeline's namespace (default %(default)s)",
    )
    ap.add_argument(
        "--rate", type=float, help="frames per second (default: the dataset's recorded rate)"
    )
    ap.add_argument(
        "--frames",
        type=int,
        default=0,
        help="stop after this many frames (0: no limit); without --loop also at the dataset's end",
    )
    ap.add_argument("--loop", action="store_true", help="start again at the end of the dataset")
    ap.add_argument("--robot", type=Path, help="the robot's URDF, armpose.toml or directory")
    ap.add_argument("--joint-order", type=Path, help="file of actuated joint names, one a line")
    ap.add_argument("--decoder", choices=["auto", "pillow", "stdlib"], default="auto")
    ap.add_argument("--verbose", action="store_true", help="a line per published frame")
    # The standard options the launcher (`armpose up`) gives the capture stage, so that this
    # script can take its place: `[stages.capture] exec = ".../publish_dataset.py"`.
    stage = ap.add_argument_group("options of the capture stage (for `armpose up`)")
    stage.add_argument(
        "--status-every",
        type=float,
        default=5.0,
        help="seconds between status lines on stderr (0: none; default %(default)s)",
    )
    stage.add_argument("--cpus", help="CPUs to pin this process to, e.g. 0,1")
    stage.add_argument("--source", default="replay", help="only `replay` (a dataset) is supported")
    stage.add_argument("--threads", type=int, help="accepted and ignored (one thread)")
    stage.add_argument("--seed", type=int, help="accepted and ignored (no live renderer)")
    stage.add_argument("--lockstep", action="store_true", help="not supported")
    args = ap.parse_args()
    try:
        if args.source != "replay":
            raise UsageError(f"--source {args.source}: this publisher only replays datasets")
        if args.lockstep:
            raise UsageError("--lockstep is not supported by this publisher")
        if args.cpus:
            os.sched_setaffinity(0, {int(c) for c in args.cpus.split(",")})
        return run(args)
    except UsageError as e:
        # Exit code 2: a configuration error, which the launcher does not restart.
        print(f"error: {e}", file=sys.stderr)
        return 2


def run(args) -> int:
    data_dir: Path = args.data
    try:
        manifest = json.loads((data_dir / "manifest.json").read_text())
        records = [
            json.loads(line)
            for line in (data_dir / "frames.jsonl").read_text().splitlines()
            if line.strip()
        ]
    except (OSError, json.JSONDecodeError) as e:
        raise UsageError(f"reading the dataset {data_dir}: {e}")
    if not records:
        raise UsageError(f"{data_dir}: the dataset has no frames")
    cam = manifest["camera"]
    width, height = int(cam["width"]), int(cam["height"])
    robot = manifest.get("robot", {})
    robot_hash = msg.robot_hash_u64(robot.get("hash", ""))
    rate = args.rate or float(manifest.get("frame_rate_hz") or 5.0)
    if not rate > 0:
        raise UsageError(f"--rate must be positive, got {rate}")

    # Joint order.
    if args.joint_order:
        joints = read_joint_order(args.joint_order)
        order_from = str(args.joint_order)
    else:
        robot_path = args.robot or (
            resolve_robot_source(robot["source"], data_dir) if robot.get("source") else None
        )
        if robot_path is None:
            raise UsageError(
                "the manifest names no robot.source; pass --robot URDF or --joint-order FILE"
            )
        urdf = urdf_of(robot_path)
        joints = actuated_joints_of_urdf(urdf)
        order_from = str(urdf)
    if not joints or len(joints) > msg.MAX_JOINTS:
        raise UsageError(f"{len(joints)} actuated joints from {order_from}; 1..{msg.MAX_JOINTS} fit")
    missing = [j for j in joints if j not in records[0]["encoders"]]
    if missing:
        raise UsageError(
            f"the dataset's encoders lack joint(s) {', '.join(missing)} of {order_from}: "
            "another robot?"
        )

    decoder_name, decode = make_decoder(args.decoder)

    import iceoryx2 as iox2

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    ns = args.namespace
    try:
        node = msg.create_node("armpose-py-publish-dataset")
        enc_service = msg.open_topic(node, ns, msg.ENCODERS, msg.EncoderReading)
        depth_service = msg.open_topic(
            node, ns, msg.DEPTH, iox2.Slice[ctypes.c_uint16], msg.DepthHeader
        )
        enc_pub = enc_service.publisher_builder().max_loaned_samples(2).create()
        depth_pub = (
            depth_service.publisher_builder()
            .initial_max_slice_len(width * height)
            .max_loaned_samples(2)
            .create()
        )
        enc_notifier = msg.open_event(node, ns, msg.ENCODERS).notifier_builder().create()
        depth_notifier = msg.open_event(node, ns, msg.DEPTH).notifier_builder().create()
    except Exception as e:
        if stop_requests:
            return 0
        print(
            f"error: cannot open the topics {ns}/encoders and {ns}/depth "
            f"({type(e).__name__}: {e})",
            file=sys.stderr,
        )
        return 2

    print(
        f"publishing {width}x{height} depth and {len(joints)} encoders of robot "
        f"{robot.get('name', '?')} at {rate:g} Hz on {ns}/depth, {ns}/encoders "
        f"(joint order from {order_from}; PNG decoder {decoder_name})",
        file=sys.stderr,
        flush=True,
    )

    period = 1.0 / rate
    next_t = time.monotonic()
    sent = 0  # frames published: the messages' sequence number
    index = 0  # frames of the dataset read, over all passes
    unreadable = 0  # frames skipped in a row
    slow = 0
    last_status = time.monotonic()
    while not stop_requests and (args.frames <= 0 or sent < args.frames):
        if index >= len(records) and not args.loop:
            break  # the dataset once
        rec = records[index % len(records)]
        index += 1
        try:
            w, h, depth = decode(data_dir / rec["depth"])
            if (w, h) != (width, height):
                raise UsageError(f"{w}x{h} pixels, the manifest says {width}x{height}")
        except (OSError, UsageError, zlib.error, ValueError) as e:
            # As the capture stage does: log the frame that cannot be read and go on.
            print(f"skipping frame {rec.get('depth')}: {e}", file=sys.stderr)
            unreadable += 1
            if unreadable >= len(records):
                raise UsageError("no frame of the dataset can be read")
            continue
        unreadable = 0

        delay = next_t - time.monotonic()
        if delay > 0:
            sleep_unless_stopped(delay)
            if stop_requests:
                break
        else:
            slow += 1
        next_t = max(next_t + period, time.monotonic() - period)

        captured = time.time_ns()
        # 1. The joint driver: the encoder reading at the capture time.
        reading = msg.EncoderReading(
            version=msg.FORMAT_VERSION,
            n_joints=len(joints),
            seq=sent,
            time_ns=captured,
            robot_hash=robot_hash,
        )
        for i, name in enumerate(joints):
            reading.angles[i] = float(rec["encoders"][name])
        enc_pub.loan_uninit().write_payload(reading).send()
        enc_notifier.notify()

        # 2. The camera driver: the depth frame, written straight into shared memory.
        header = msg.DepthHeader(width=width, height=height)
        header.meta = msg.FrameMeta.new(sent, captured, robot_hash)
        header.fx, header.fy = float(cam["fx"]), float(cam["fy"])
        header.cx, header.cy = float(cam["cx"]), float(cam["cy"])
        pose = rec.get("camera_pose")
        if pose:  # an external camera whose pose in the robot base frame is known
            header.meta.camera_pose[:] = list(pose["translation"]) + list(pose["rotation_xyzw"])
            header.meta.flags |= msg.FLAG_CAMERA_POSE_KNOWN
        header.meta.trace.received_ns[0] = captured
        sample = depth_pub.loan_slice_uninit(width * height)
        header.meta.trace.published_ns[0] = time.time_ns()
        ctypes.memmove(sample.user_header_ptr, ctypes.byref(header), ctypes.sizeof(header))
        addr, _n = depth.buffer_info()
        ctypes.memmove(sample.payload_ptr, addr, width * height * 2)
        sample.assume_init().send()
        depth_notifier.notify()

        sent += 1
        if args.verbose:
            print(f"sent frame {sent - 1} ({rec['depth']})", flush=True)
        if args.status_every > 0 and time.monotonic() - last_status >= args.status_every:
            print(f"published {sent} frames", file=sys.stderr, flush=True)
            last_status = time.monotonic()
    if stop_requests:
        # A termination request is a clean end (exit 0), as for the Rust stages.
        print(f"stopped by {stop_requests[0]} after {sent} frames", file=sys.stderr)
        return 0
    note = f"; {slow} frames late (decoding slower than {rate:g} Hz)" if slow > 1 else ""
    print(f"published {sent} frames{note}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
