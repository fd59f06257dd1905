#!/usr/bin/env python3
"""ROS 2 recordings for the tests, read and written with third-party tools only (the `mcap` and
`mcap-ros2-support` packages and `rosbags`), never with armpose's own code.

  read FILE              decode every message of FILE with both readers; print a JSON summary
  rewrite IN OUT [...]   write IN's depth, camera info and joint states again, changed as asked,
                         with mcap-ros2-support's writer and the ROS 2 definitions below
"""

import argparse
import json
import math
import random
import struct
import sys
from pathlib import Path

# The message definitions of ROS 2 (common_interfaces), as rosbag2 stores them: written here, not
# taken from the file being rewritten.
SEP = "=" * 80 + "\n"
HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
DEFS = {
    "sensor_msgs/msg/Image": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
        "uint8 is_bigendian\nuint32 step\nuint8[] data\n" + SEP + HEADER + SEP + TIME
    ),
    "sensor_msgs/msg/CameraInfo": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\n"
        "float64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\n"
        "uint32 binning_y\nsensor_msgs/RegionOfInterest roi\n" + SEP + HEADER + SEP + TIME
        + SEP + "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\n"
        "uint32 height\nuint32 width\nbool do_rectify\n"
    ),
    "sensor_msgs/msg/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
        "float64[] effort\n" + SEP + HEADER + SEP + TIME
    ),
}


def ns_of(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def read(path):
    """Every message of the file decoded by mcap-ros2-support and by rosbags."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {"mcap_ros2": {}, "rosbags": {}, "types": {}}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        out["profile"] = header.profile
        for schema, channel, message, msg in reader.iter_decoded_messages():
            t = channel.topic
            out["mcap_ros2"][t] = out["mcap_ros2"].get(t, 0) + 1
            out["types"][t] = schema.name
            out.setdefault("encodings", {})[t] = [schema.encoding, channel.message_encoding]
            if schema.name == "sensor_msgs/msg/Image":
                first = out.setdefault("first_image", {})
                if t not in first:
                    data = bytes(msg.data)
                    if msg.encoding == "16UC1":
                        px = struct.unpack(f"<{len(data) // 2}H", data)
                        total = sum(px)
                    else:
                        total = sum(data)
                    first[t] = {
                        "encoding": msg.encoding,
                        "size": [msg.width, msg.height],
                        "step": msg.step,
                        "sum": total,
                        "stamp_ns": ns_of(msg.header.stamp),
                        "frame_id": msg.header.frame_id,
                    }
            elif schema.name == "sensor_msgs/msg/JointState":
                first = out.setdefault("first_joint_state", {})
                if t not in first:
                    first[t] = {
                        "names": list(msg.name),
                        "positions": list(msg.position),
                        "stamp_ns": ns_of(msg.header.stamp),
                    }
            elif schema.name == "sensor_msgs/msg/CameraInfo":
                out.setdefault("camera_info", {"k": list(msg.k), "size": [msg.width, msg.height]})
            elif schema.name == "visualization_msgs/msg/MarkerArray":
                first = out.setdefault("first_markers", {})
                if t not in first:
                    first[t] = {
                        "count": len(msg.markers),
                        "types": sorted({m.type for m in msg.markers if m.action == 0}),
                        "first_action": msg.markers[0].action if msg.markers else None,
                        "alpha": [round(m.color.a, 3) for m in msg.markers][:3],
                    }
            elif schema.name == "tf2_msgs/msg/TFMessage":
                first = out.setdefault("first_tf", {})
                if t not in first:
                    first[t] = sorted(tr.child_frame_id for tr in msg.transforms)
            elif schema.name == "std_msgs/msg/String" and t == "/robot_description":
                out["robot_description_starts"] = msg.data.lstrip()[:40]

    from rosbags.highlevel import AnyReader

    with AnyReader([Path(path)]) as reader:
        for connection, _timestamp, raw in reader.messages(connections=reader.connections):
            reader.deserialize(raw, connection.msgtype)
            t = connection.topic
            out["rosbags"][t] = out["rosbags"].get(t, 0) + 1
    print(json.dumps(out, sort_keys=True))


def rewrite(args):
    """The input's depth, camera info and joint states, written again as asked."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from mcap_ros2.writer import Writer

    drop = set(args.drop)
    rename = dict(r.split("=", 1) for r in args.rename_joint)
    frames = []  # (stamp ns, image, camera info, joint state)
    images, infos, joints = {}, {}, {}
    with open(args.input, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages():
            if schema.name == "sensor_msgs/msg/Image":
                images[ns_of(msg.header.stamp)] = msg
            elif schema.name == "sensor_msgs/msg/CameraInfo":
                infos[ns_of(msg.header.stamp)] = msg
            elif schema.name == "sensor_msgs/msg/JointState":
                joints[ns_of(msg.header.stamp)] = msg
    stamps = sorted(images)
    rng = random.Random(1)
    with open(args.output, "wb") as f:
        w = Writer(f)
        s_img = w.register_msgdef("sensor_msgs/msg/Image", DEFS["sensor_msgs/msg/Image"])
        s_info = w.register_msgdef("sensor_msgs/msg/CameraInfo", DEFS["sensor_msgs/msg/CameraInfo"])
        s_js = w.register_msgdef("sensor_msgs/msg/JointState", DEFS["sensor_msgs/msg/JointState"])

        def header(stamp, frame_id=""):
            return {
                "stamp": {"sec": stamp // 1_000_000_000, "nanosec": stamp % 1_000_000_000},
                "frame_id": frame_id,
            }

        def write_joints(stamp, names, positions):
            order = list(range(len(names)))
            if args.shuffle_joints:
                rng.shuffle(order)
            msg = {
                "header": header(stamp),
                "name": [rename.get(names[i], names[i]) for i in order],
                "position": [positions[i] for i in order],
                "velocity": [],
                "effort": [],
            }
            w.write_message("/arm/joint_states", s_js, msg, log_time=stamp, publish_time=stamp)

        # Joint states: at each frame's stamp, and in between at --joint-rate, linear between
        # frames (the readings the frames carry, on a finer clock).
        js = [(t, joints[t]) for t in sorted(joints)]
        events = []
        for k, (t, m) in enumerate(js):
            events.append((t, list(m.name), list(m.position)))
            if args.joint_rate and k + 1 < len(js):
                t1, m1 = js[k + 1]
                step = int(1e9 / args.joint_rate)
                q1 = dict(zip(m1.name, m1.position))
                u = t + step
                while u < t1:
                    a = (u - t) / (t1 - t)
                    events.append(
                        (u, list(m.name), [q + a * (q1[n] - q) for n, q in zip(m.name, m.position)])
                    )
                    u += step
        items = [(e[0], 0, e) for e in events]
        for stamp in stamps:
            items.append((stamp, 1, stamp))
        items.sort(key=lambda x: (x[0], x[1]))
        for when, kind, what in items:
            if kind == 0:
                _, names, positions = what
                if "joints" not in drop:
                    write_joints(when, names, positions)
                continue
            img = images[what]
            data = bytes(img.data)
            encoding, step = img.encoding, img.step
            if args.float_depth:
                mm = struct.unpack(f"<{len(data) // 2}H", data)
                # No return as NaN, the way a 32FC1 driver says it.
                data = struct.pack(
                    f"<{len(mm)}f", *[(d / 1000.0) if d else math.nan for d in mm]
                )
                encoding, step = "32FC1", img.width * 4
            if args.depth_encoding:
                encoding = args.depth_encoding
            if "camera_info" not in drop and what in infos:
                c = infos[what]
                w.write_message(
                    "/camera/depth/camera_info",
                    s_info,
                    {
                        "header": header(what, c.header.frame_id),
                        "height": c.height,
                        "width": c.width,
                        "distortion_model": c.distortion_model,
                        "d": list(c.d),
                        "k": list(c.k),
                        "r": list(c.r),
                        "p": list(c.p),
                        "binning_x": 0,
                        "binning_y": 0,
                        "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0,
                                "do_rectify": False},
                    },
                    log_time=what,
                    publish_time=what,
                )
            w.write_message(
                "/camera/depth/image_rect_raw",
                s_img,
                {
                    "header": header(what, img.header.frame_id),
                    "height": img.height,
                    "width": img.width,
                    "encoding": encoding,
                    "is_bigendian": 0,
                    "step": step,
                    "data": data,
                },
                log_time=what,
                publish_time=what,
            )
        w.finish()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("read")
    r.add_argument("file")
    w = sub.add_parser("rewrite")
    w.add_argument("input")
    w.add_argument("output")
    w.add_argument("--float-depth", action="store_true", help="depth as 32FC1 metres, NaN = none")
    w.add_argument("--depth-encoding", help="claim this encoding on the depth topic")
    w.add_argument("--joint-rate", type=float, default=0.0, help="joint states at this rate (Hz)")
    w.add_argument("--shuffle-joints", action="store_true", help="joints in another order")
    w.add_argument("--drop", action="append", default=[], help="camera_info or joints")
    w.add_argument("--rename-joint", action="append", default=[], metavar="OLD=NEW")
    a = ap.parse_args()
    if a.cmd == "read":
        read(a.file)
    else:
        rewrite(a)


if __name__ == "__main__":
    sys.exit(main())
