#!/usr/bin/env python3
"""The ROS 2 side of the live tests, on Cyclone DDS (the `cyclonedds` package), never on
armpose's own code: the messages are declared here from their ROS 2 definitions, with the DDS
names rmw gives them (`rt/` topics, `pkg::msg::dds_::Type_` types).

  drive MCAP [...]     play a recording's depth images, camera info and joint states live, as a
                       camera driver and an arm driver would (read with mcap-ros2-support)
  listen OUT [...]     take what armpose publishes under /armpose/ and write it as JSON lines
  wait-for TOPIC       wait until a writer of TOPIC is on the graph

Run with CYCLONEDDS_URI set to a unicast-only configuration (the tests do); nothing here opens a
socket of its own.
"""

import argparse
import json
import math
import random
import struct
import sys
import time
from dataclasses import dataclass, field

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


# --- The ROS 2 messages (common_interfaces, Jazzy), as DDS structs ------------------------------


@dataclass
class Time_(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header_(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time_ = field(default_factory=Time_)
    frame_id: str = ""


@dataclass
class Image_(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header_ = field(default_factory=Header_)
    height: uint32 = 0
    width: uint32 = 0
    encoding: str = ""
    is_bigendian: uint8 = 0
    step: uint32 = 0
    data: sequence[uint8] = field(default_factory=list)


@dataclass
class ImageBytes_(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    """Image_ with `data` as bytes: the same wire bytes (a uint32 length, then the bytes), but
    serialised in one copy rather than element by element (about 50 ms per 614 KB image)."""

    header: Header_ = field(default_factory=Header_)
    height: uint32 = 0
    width: uint32 = 0
    encoding: str = ""
    is_bigendian: uint8 = 0
    step: uint32 = 0
    data: bytes = b""


# `bytes` has no XTypes type object: the twin announces Image_'s, whose wire layout it shares
# (cyclonedds 11.0.1's type data attributes; `selftest` checks that both give the same bytes).
Image_.__idl__.fill_type_data()
ImageBytes_.__idl__._xt_data = Image_.__idl__._xt_data
ImageBytes_.__idl__._xt_bytedata = Image_.__idl__._xt_bytedata


@dataclass
class RegionOfInterest_(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: uint32 = 0
    y_offset: uint32 = 0
    height: uint32 = 0
    width: uint32 = 0
    do_rectify: bool = False


@dataclass
class CameraInfo_(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header_ = field(default_factory=Header_)
    height: uint32 = 0
    width: uint32 = 0
    distortion_model: str = ""
    d: sequence[float64] = field(default_factory=list)
    k: array[float64, 9] = field(default_factory=lambda: [0.0] * 9)
    r: array[float64, 9] = field(default_factory=lambda: [0.0] * 9)
    p: array[float64, 12] = field(default_factory=lambda: [0.0] * 12)
    binning_x: uint32 = 0
    binning_y: uint32 = 0
    roi: RegionOfInterest_ = field(default_factory=RegionOfInterest_)


@dataclass
class JointState_(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header_ = field(default_factory=Header_)
    name: sequence[str] = field(default_factory=list)
    position: sequence[float64] = field(default_factory=list)
    velocity: sequence[float64] = field(default_factory=list)
    effort: sequence[float64] = field(default_factory=list)


@dataclass
class Vector3_(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion_(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Transform_(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3_ = field(default_factory=Vector3_)
    rotation: Quaternion_ = field(default_factory=Quaternion_)


@dataclass
class TransformStamped_(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header_ = field(default_factory=Header_)
    child_frame_id: str = ""
    transform: Transform_ = field(default_factory=Transform_)


@dataclass
class TFMessage_(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped_] = field(default_factory=list)


@dataclass
class String_(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str = ""


@dataclass
class Point_(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Pose_(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point_ = field(default_factory=Point_)
    orientation: Quaternion_ = field(default_factory=Quaternion_)


@dataclass
class ColorRGBA_(IdlStruct, typename="std_msgs::msg::dds_::ColorRGBA_"):
    r: float32 = 0.0
    g: float32 = 0.0
    b: float32 = 0.0
    a: float32 = 0.0


@dataclass
class Duration_(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class UVCoordinate_(IdlStruct, typename="visualization_msgs::msg::dds_::UVCoordinate_"):
    u: float32 = 0.0
    v: float32 = 0.0


@dataclass
class MeshFile_(IdlStruct, typename="visualization_msgs::msg::dds_::MeshFile_"):
    filename: str = ""
    data: sequence[uint8] = field(default_factory=list)


@dataclass
class CompressedImage_(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header_ = field(default_factory=Header_)
    format: str = ""
    data: sequence[uint8] = field(default_factory=list)


@dataclass
class Marker_(IdlStruct, typename="visualization_msgs::msg::dds_::Marker_"):
    header: Header_ = field(default_factory=Header_)
    ns: str = ""
    id: int32 = 0
    type: int32 = 0
    action: int32 = 0
    pose: Pose_ = field(default_factory=Pose_)
    scale: Vector3_ = field(default_factory=Vector3_)
    color: ColorRGBA_ = field(default_factory=ColorRGBA_)
    lifetime: Duration_ = field(default_factory=Duration_)
    frame_locked: bool = False
    points: sequence[Point_] = field(default_factory=list)
    colors: sequence[ColorRGBA_] = field(default_factory=list)
    texture_resource: str = ""
    texture: CompressedImage_ = field(default_factory=CompressedImage_)
    uv_coordinates: sequence[UVCoordinate_] = field(default_factory=list)
    text: str = ""
    mesh_resource: str = ""
    mesh_file: MeshFile_ = field(default_factory=MeshFile_)
    mesh_use_embedded_materials: bool = False


@dataclass
class MarkerArray_(IdlStruct, typename="visualization_msgs::msg::dds_::MarkerArray_"):
    markers: sequence[Marker_] = field(default_factory=list)


def qos(reliable=True, latched=False, depth=10):
    """ROS 2's QoS profiles: the default (reliable, volatile, keep-last 10), sensor data
    (best-effort, keep-last 5), latched (reliable, transient-local, keep-last 1)."""
    policies = [
        Policy.Reliability.Reliable(duration(seconds=1)) if reliable else Policy.Reliability.BestEffort,
        Policy.Durability.TransientLocal if latched else Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
    ]
    return Qos(*policies)


def dds(topic):
    """The DDS topic of a ROS 2 topic."""
    return "rt" + topic


def ns_of(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def time_of(ns):
    return Time_(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# --- drive: a camera driver and an arm driver ---------------------------------------------------


def read_recording(path, frames):
    """The recording's depth images, camera infos and joint states, decoded by mcap-ros2-support."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    images, infos, joints, static = [], [], [], []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _message, msg in reader.iter_decoded_messages():
            if schema.name == "sensor_msgs/msg/Image" and channel.topic != "/armpose/labels":
                if frames is None or len(images) < frames:
                    images.append(msg)
            elif schema.name == "sensor_msgs/msg/CameraInfo":
                infos.append(msg)
            elif schema.name == "sensor_msgs/msg/JointState":
                joints.append(msg)
            elif schema.name == "tf2_msgs/msg/TFMessage":
                static.append(msg)
    if not images or not infos or not joints:
        sys.exit(f"dds_peer: {path} lacks depth images, camera info or joint states")
    return images, infos, joints, static


def header_of(h, stamp_ns=None):
    return Header_(stamp=time_of(ns_of(h.stamp) if stamp_ns is None else stamp_ns), frame_id=h.frame_id)


def depth_message(img, encoding):
    """The image as the driver sends it: 16UC1 millimetres as recorded, or 32FC1 metres with
    NaN where the sensor returned nothing."""
    data = bytes(img.data)
    if encoding == "16UC1":
        return ImageBytes_(header_of(img.header), img.height, img.width, "16UC1", 0, img.width * 2, data)
    mm = struct.unpack(f"<{len(data) // 2}H", data)
    metres = struct.pack(f"<{len(mm)}f", *[(v / 1000.0) if v else math.nan for v in mm])
    return ImageBytes_(header_of(img.header), img.height, img.width, "32FC1", 0, img.width * 4, metres)


def joint_readings(joints, factor, shuffle, seed):
    """The arm driver's readings: between each two recorded ones, `factor` readings interpolated
    linearly in time, each in its own (shuffled) joint order; (stamp ns, names, positions)."""
    rng = random.Random(seed)
    out = []
    for a, b in zip(joints, joints[1:] + [None]):
        ta = ns_of(a.header.stamp)
        tb = ns_of(b.header.stamp) if b is not None else None
        pos_b = dict(zip(b.name, b.position)) if b is not None else None
        for k in range(factor if b is not None else 1):
            frac = k / factor
            t = ta + int(round(frac * (tb - ta))) if b is not None else ta
            values = [
                (n, p if pos_b is None else p + frac * (pos_b.get(n, p) - p))
                for n, p in zip(a.name, a.position)
            ]
            if shuffle:
                rng.shuffle(values)
            out.append((t, [n for n, _ in values], [p for _, p in values]))
    return out


def drive(args):
    images, infos, joints, static = read_recording(args.mcap, args.frames)
    dp = DomainParticipant(args.domain)
    sensor = qos(reliable=not args.best_effort, depth=5)
    depth_w = None
    if not args.no_depth:
        depth_w = DataWriter(dp, Topic(dp, dds(args.depth_topic), ImageBytes_, qos=sensor), qos=sensor)
    info_w = None
    if not args.no_camera_info:
        info_topic = args.depth_topic.rsplit("/", 1)[0] + "/camera_info"
        info_w = DataWriter(dp, Topic(dp, dds(info_topic), CameraInfo_, qos=sensor), qos=sensor)
    js_w = DataWriter(dp, Topic(dp, dds(args.joints_topic), JointState_, qos=qos()), qos=qos())
    if args.tf_static:
        latched = qos(latched=True, depth=1)
        tfs_w = DataWriter(dp, Topic(dp, dds("/tf_static"), TFMessage_, qos=latched), qos=latched)
        transforms = []
        for spec in args.tf_static:
            parent, child, x, y, z, qx, qy, qz, qw = spec.split(",")
            transforms.append(TransformStamped_(
                Header_(time_of(0), parent), child,
                Transform_(Vector3_(float(x), float(y), float(z)),
                           Quaternion_(float(qx), float(qy), float(qz), float(qw)))))
        tfs_w.write(TFMessage_(transforms))
    depth_msgs = [depth_message(i, args.encoding) for i in images]
    readings = joint_readings(joints, args.joint_factor, args.shuffle, args.seed)
    if args.drop_joint:
        readings = [(t, [n for n in ns if n != args.drop_joint],
                     [p for n, p in zip(ns, ps) if n != args.drop_joint]) for t, ns, ps in readings]
    # Wait for the set's reader of the images before the first frame, so that none is lost to a
    # reader that is still matching; then wait a little more for the stages behind it.
    t0 = time.time()
    if depth_w is not None:
        while depth_w.get_publication_matched_status().current_count == 0:
            if time.time() - t0 > args.match_timeout:
                sys.exit(f"dds_peer: no reader of {args.depth_topic} after {args.match_timeout} s")
            time.sleep(0.02)
    time.sleep(args.settle)
    print(f"dds_peer: matched after {time.time() - t0:.2f} s; {len(depth_msgs)} images at {args.rate} Hz",
          file=sys.stderr, flush=True)
    # Real time: image i at start + (stamp_i - stamp_0); the joint readings in between, each at
    # its own stamp's time, a reading at or after an image's stamp sent with the image. With
    # --stamp-now each image (and its camera info) is stamped with the wall clock at its send and
    # the readings sent with it are moved by as much, keeping their spacing from it.
    s0 = ns_of(images[0].header.stamp)
    period_ns = 1e9 / args.rate
    start = time.monotonic()
    j = 0
    sent = []
    shift = 0
    for k, msg in enumerate(depth_msgs * args.passes):
        i = k % len(depth_msgs)
        if i == 0:
            j = 0
        t_img = ns_of(msg.header.stamp)
        due = start + k * period_ns / 1e9
        if args.stamp_now:
            time.sleep(max(0.0, due - time.monotonic()))
            shift = time.time_ns() - t_img
            msg = ImageBytes_(header_of(msg.header, t_img + shift), msg.height, msg.width, msg.encoding, 0,
                              msg.step, msg.data)
        while j < len(readings) and readings[j][0] <= t_img + args.joint_lead_ns:
            t, names, positions = readings[j]
            js_w.write(JointState_(Header_(time_of(t + shift), ""), names, positions, [], []))
            j += 1
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        if info_w is not None:
            info = infos[min(i, len(infos) - 1)]
            info_w.write(CameraInfo_(header_of(msg.header), info.height, info.width, info.distortion_model,
                                     list(info.d), list(info.k), list(info.r), list(info.p),
                                     info.binning_x, info.binning_y,
                                     RegionOfInterest_(info.roi.x_offset, info.roi.y_offset, info.roi.height,
                                                       info.roi.width, info.roi.do_rectify)))
        if args.encoding_override:
            msg = ImageBytes_(msg.header, msg.height, msg.width, args.encoding_override, 0, msg.step, msg.data)
        write_ns = time.time_ns()
        if depth_w is not None:
            depth_w.write(msg)
        sent.append({"stamp_ns": t_img + shift, "write_ns": write_ns, "sent_ns": time.time_ns()})
    while j < len(readings):
        t, names, positions = readings[j]
        js_w.write(JointState_(Header_(time_of(t + shift), ""), names, positions, [], []))
        j += 1
    time.sleep(args.linger)
    if args.sent:
        with open(args.sent, "w") as f:
            for s in sent:
                f.write(json.dumps(s) + "\n")
    print(f"dds_peer: sent {len(sent)} images", file=sys.stderr, flush=True)


# --- listen: what armpose publishes -------------------------------------------------------------

CHANNELS = {
    "/armpose/joint_states": (JointState_, False),
    "/armpose/encoder_joint_states": (JointState_, False),
    "/armpose/markers": (MarkerArray_, False),
    "/armpose/labels/image": (Image_, False),
    "/armpose/labels/colour": (Image_, False),
    "/armpose/depth/image": (Image_, False),
    "/armpose/depth/camera_info": (CameraInfo_, False),
    "/tf": (TFMessage_, False),
    "/armpose/robot_description": (String_, True),
}


def summary(topic, m):
    """What the tests check of a message."""
    if isinstance(m, JointState_):
        return {"stamp_ns": ns_of(m.header.stamp), "names": list(m.name), "position": list(m.position)}
    if isinstance(m, Image_):
        return {"stamp_ns": ns_of(m.header.stamp), "encoding": m.encoding, "size": [m.width, m.height],
                "bytes": len(m.data), "frame_id": m.header.frame_id}
    if isinstance(m, CameraInfo_):
        return {"stamp_ns": ns_of(m.header.stamp), "size": [m.width, m.height], "k": list(m.k)}
    if isinstance(m, MarkerArray_):
        return {"count": len(m.markers), "types": sorted({x.type for x in m.markers})}
    if isinstance(m, TFMessage_):
        return {"frames": sorted(t.child_frame_id for t in m.transforms),
                "parents": sorted({t.header.frame_id for t in m.transforms})}
    if isinstance(m, String_):
        return {"starts": m.data.lstrip()[:40], "length": len(m.data)}
    return {}


def listen(args):
    dp = DomainParticipant(args.domain)
    topics = args.topic or ["/armpose/joint_states"]
    readers = {}
    for t in topics:
        kind, latched = CHANNELS[t]
        q = qos(latched=latched, depth=1 if latched else 50)
        readers[t] = DataReader(dp, Topic(dp, dds(t), kind, qos=q), qos=q)
    deadline = time.time() + args.seconds
    last_new = None
    count = 0
    with open(args.out, "w") as out:
        while time.time() < deadline:
            got = False
            for t, r in readers.items():
                for m in r.take(N=64):
                    rec = {"topic": t, "received_ns": time.time_ns()}
                    rec.update(summary(t, m))
                    out.write(json.dumps(rec) + "\n")
                    got, count = True, count + 1
            out.flush()
            if got:
                last_new = time.time()
            elif args.idle and last_new is not None and time.time() - last_new > args.idle:
                break
            if args.count and count >= args.count:
                break
            time.sleep(0.002)
    print(f"dds_peer: received {count} messages", file=sys.stderr, flush=True)


def wait_for(args):
    """Waits until a writer of the topic is there (a reader of it matches)."""
    dp = DomainParticipant(args.domain)
    kind, latched = CHANNELS.get(args.topic, (JointState_, False))
    q = qos(reliable=False, latched=False)
    r = DataReader(dp, Topic(dp, dds(args.topic), kind, qos=q), qos=q)
    t0 = time.time()
    while r.get_subscription_matched_status().current_count == 0:
        if time.time() - t0 > args.seconds:
            sys.exit(f"dds_peer: no writer of {args.topic} after {args.seconds} s")
        time.sleep(0.05)


def selftest(_args):
    """The bytes twin serialises as the element-by-element type does."""
    h = Header_(Time_(12, 34), "camera")
    a = Image_(h, 2, 3, "16UC1", 0, 6, list(range(12))).serialize()
    b = ImageBytes_(h, 2, 3, "16UC1", 0, 6, bytes(range(12))).serialize()
    assert a == b, (a, b)
    print("dds_peer: the bytes twin is the same CDR")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--domain", type=int, default=0)
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("drive")
    d.add_argument("mcap")
    d.add_argument("--rate", type=float, default=30.0)
    d.add_argument("--frames", type=int)
    d.add_argument("--encoding", choices=["16UC1", "32FC1"], default="16UC1")
    d.add_argument("--encoding-override", help="send images whose encoding field says this")
    d.add_argument("--depth-topic", default="/camera/depth/image_raw")
    d.add_argument("--joints-topic", default="/joint_states")
    d.add_argument("--joint-factor", type=int, default=5, help="joint readings per image")
    d.add_argument("--joint-lead-ns", type=int, default=0,
                   help="send the readings up to this long after an image's stamp before it")
    d.add_argument("--shuffle", action="store_true", help="each reading in its own joint order")
    d.add_argument("--seed", type=int, default=1)
    d.add_argument("--best-effort", action="store_true", help="the camera's sensor-data QoS")
    d.add_argument("--no-camera-info", action="store_true")
    d.add_argument("--no-depth", action="store_true")
    d.add_argument("--drop-joint", help="leave this joint out of every reading")
    d.add_argument("--tf-static", action="append",
                   help="parent,child,x,y,z,qx,qy,qz,qw on /tf_static (repeatable)")
    d.add_argument("--match-timeout", type=float, default=60.0)
    d.add_argument("--settle", type=float, default=2.0, help="seconds after the match")
    d.add_argument("--linger", type=float, default=1.0)
    d.add_argument("--sent", help="write each image's stamp, the start of its write and its send time (when "
                                  "the write returned) here (JSON lines)")
    d.add_argument("--stamp-now", action="store_true",
                   help="stamp each image, its camera info and its joint readings with the wall clock when the "
                        "image's send begins (the readings keep their spacing from the image's recorded stamp)")
    d.add_argument("--passes", type=int, default=1, help="play the images this many times over")
    d.set_defaults(run=drive)
    lst = sub.add_parser("listen")
    lst.add_argument("out")
    lst.add_argument("--topic", action="append", choices=sorted(CHANNELS))
    lst.add_argument("--seconds", type=float, default=60.0)
    lst.add_argument("--idle", type=float, help="stop this long after the last message")
    lst.add_argument("--count", type=int)
    lst.set_defaults(run=listen)
    w = sub.add_parser("wait-for")
    w.add_argument("topic")
    w.add_argument("--seconds", type=float, default=60.0)
    w.set_defaults(run=wait_for)
    s = sub.add_parser("selftest")
    s.set_defaults(run=selftest)
    args = p.parse_args()
    args.run(args)


if __name__ == "__main__":
    main()
