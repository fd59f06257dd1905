"""ctypes mirrors of the armpose messages, and the topics with the limits they are created with.

The Rust definitions are the reference: common/messages/src/{meta.rs,payload.rs,topic.rs}. Every
message there is ``#[repr(C)]`` with an explicit iceoryx2 type name; each class here declares the
same fields in the same order with the same types, and returns the same name from
``type_name()``, which the iceoryx2 package uses instead of the Python class name. iceoryx2
compares type name, size and alignment when a service is opened, so a mismatch shows up as an
open error, never as garbage.

``python3 armpose_messages.py`` prints the size and alignment of every struct and checks them
against the Rust layout (the numbers below are those of the Rust structs).
"""

import ctypes
from dataclasses import dataclass
from typing import Optional

# common/messages/src/lib.rs
FORMAT_VERSION = 2
MAX_JOINTS = 64
MAX_ESTIMATED = 48

# Stage indices into Trace and FrameMeta.skipped (meta.rs `Stage`).
STAGES = ("capture", "classify", "vote", "kinematics")

# FrameMeta.flags bits (meta.rs `flags`).
FLAG_CAMERA_POSE_KNOWN = 1
FLAG_LOCKSTEP = 2

# Pose.status values (payload.rs `PoseStatus`).
POSE_STATUS = {
    0: "converged",
    1: "estimates_only",
    2: "encoders",
    3: "no_encoders",
}

u32 = ctypes.c_uint32
u64 = ctypes.c_uint64
f32 = ctypes.c_float
f64 = ctypes.c_double


class Trace(ctypes.Structure):
    """Per-stage receive and publish times (ns since the Unix epoch; 0 = not passed)."""

    _fields_ = [
        ("received_ns", u64 * 4),
        ("published_ns", u64 * 4),
    ]

    @staticmethod
    def type_name() -> str:
        return "armpose::Trace"


class FrameMeta(ctypes.Structure):
    """The header of every frame-derived message."""

    _fields_ = [
        ("version", u32),
        ("flags", u32),
        ("seq", u64),
        ("capture_time_ns", u64),
        ("robot_hash", u64),
        ("trace", Trace),
        ("skipped", u32 * 4),
        ("camera_pose", f64 * 7),
    ]

    @staticmethod
    def type_name() -> str:
        return "armpose::FrameMeta"

    @classmethod
    def new(cls, seq: int, capture_time_ns: int, robot_hash: int) -> "FrameMeta":
        """A fresh header, as Rust's ``FrameMeta::new`` makes it."""
        m = cls()
        m.version = FORMAT_VERSION
        m.seq = seq
        m.capture_time_ns = capture_time_ns
        m.robot_hash = robot_hash
        m.camera_pose[6] = 1.0  # identity rotation (x, y, z, w)
        return m

    def published_at_source_ns(self) -> int:
        """Wall-clock time the capture stage took the frame (Rust's ``published_at_source_ns``):
        the trace's capture stamp, or the sensor time when the source did not stamp its trace."""
        return self.trace.received_ns[0] or self.capture_time_ns


class DepthHeader(ctypes.Structure):
    """User header of a depth frame; the payload is a ``[u16]`` slice of width * height (mm)."""

    _fields_ = [
        ("meta", FrameMeta),
        ("width", u32),
        ("height", u32),
        ("fx", f64),
        ("fy", f64),
        ("cx", f64),
        ("cy", f64),
    ]

    @staticmethod
    def type_name() -> str:
        return "armpose::DepthHeader"


class EncoderReading(ctypes.Structure):
    """One reading of the joint encoders (actuated joints in URDF order)."""

    _fields_ = [
        ("version", u32),
        ("n_joints", u32),
        ("seq", u64),
        ("time_ns", u64),
        ("robot_hash", u64),
        ("angles", f64 * MAX_JOINTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "armpose::EncoderReading"


class Pose(ctypes.Structure):
    """The corrected pose of a frame: the pipeline's output."""

    _fields_ = [
        ("meta", FrameMeta),
        ("n_joints", u32),
        ("n_points", u32),
        ("corrected", f64 * MAX_JOINTS),
        ("encoders", f64 * MAX_JOINTS),
        ("encoder_time_ns", u64),
        ("points", (f32 * 3) * MAX_ESTIMATED),
        ("residual_m", f32),
        ("iterations", u32),
        ("used", u32),
        ("status", u32),
        ("dense_rms_m", f32),
        ("dense_inliers", f32),
        ("bias", f64 * MAX_JOINTS),
        ("bias_sigma", f64 * MAX_JOINTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "armpose::Pose"


class Truth(ctypes.Structure):
    """Ground truth of a frame (synthetic sources only; for evaluators)."""

    _fields_ = [
        ("meta", FrameMeta),
        ("n_joints", u32),
        ("n_points", u32),
        ("angles", f64 * MAX_JOINTS),
        ("points", (f32 * 3) * MAX_ESTIMATED),
        ("visible_pixels", u32 * MAX_ESTIMATED),
        ("camera_pose", f64 * 7),
    ]

    @staticmethod
    def type_name() -> str:
        return "armpose::Truth"


# Bytes for the joint names in RobotInfo (payload.rs `ROBOT_NAMES_BYTES`).
ROBOT_NAMES_BYTES = 4096


class RobotInfo(ctypes.Structure):
    """The robot the pipeline runs, with its joint names in the order of a pose's angles."""

    _fields_ = [
        ("version", u32),
        ("n_joints", u32),
        ("robot_hash", u64),
        ("name", ctypes.c_uint8 * 64),
        ("table_hash", ctypes.c_uint8 * 64),
        ("joint_names", ctypes.c_uint8 * ROBOT_NAMES_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "armpose::RobotInfo"

    def robot_name(self) -> str:
        return bytes(self.name).split(b"\0")[0].decode("utf-8", "replace")

    def names(self) -> list:
        parts = bytes(self.joint_names).split(b"\0")
        return [p.decode("utf-8", "replace") for p in parts[: self.n_joints]]


# (size, alignment) of the Rust structs, worked out from their repr(C) layout.
RUST_LAYOUT = {
    Trace: (64, 8),
    FrameMeta: (168, 8),
    DepthHeader: (208, 8),
    EncoderReading: (544, 8),
    Pose: (2832, 8),
    Truth: (1512, 8),
    RobotInfo: (4240, 8),
}


@dataclass(frozen=True)
class Topic:
    """A topic and the iceoryx2 limits its service is created with (topic.rs)."""

    name: str
    max_publishers: int
    max_subscribers: int
    buffer: int
    history: int
    borrowed: int

    def service_name(self, namespace: str) -> str:
        return f"{namespace}/{self.name}"


DEPTH = Topic("depth", 2, 6, 2, 0, 1)
ENCODERS = Topic("encoders", 2, 6, 256, 0, 2)
LABELS = Topic("labels", 2, 6, 2, 0, 1)
VOTES = Topic("votes", 2, 6, 2, 0, 1)
JOINTS = Topic("joints", 2, 8, 4, 0, 2)
POSE = Topic("pose", 2, 12, 16, 1, 2)
TRUTH = Topic("truth", 2, 8, 64, 0, 2)
ROBOT = Topic("robot", 2, 12, 2, 1, 1)
RECORDED = Topic("recorded", 2, 4, 16, 0, 2)
TOPICS = {
    t.name: t for t in (DEPTH, ENCODERS, LABELS, VOTES, JOINTS, POSE, TRUTH, ROBOT, RECORDED)
}

DEFAULT_NAMESPACE = "armpose"


def robot_hash_u64(table_hash: str) -> int:
    """The robot identity carried in messages: the first 16 hex digits of the table hash."""
    try:
        return int(table_hash[:16], 16) if len(table_hash) >= 16 else 0
    except ValueError:
        return 0


def open_topic(node, namespace: str, topic: Topic, payload, user_header=None):
    """Opens (or creates) a topic's publish-subscribe service with exactly the limits the Rust
    stages use (common/stage/src/ports.rs), so that whichever process comes first creates it the
    way the others expect. ``payload`` is a ctypes type or ``iox2.Slice[...]``."""
    import iceoryx2 as iox2

    builder = node.service_builder(iox2.ServiceName.new(topic.service_name(namespace)))
    builder = builder.publish_subscribe(payload)
    if user_header is not None:
        builder = builder.user_header(user_header)
    return (
        builder.enable_safe_overflow(True)
        .max_publishers(topic.max_publishers)
        .max_subscribers(topic.max_subscribers)
        .subscriber_max_buffer_size(topic.buffer)
        .history_size(topic.history)
        .subscriber_max_borrowed_samples(max(topic.borrowed, 2))
        .open_or_create()
    )


def open_event(node, namespace: str, topic: Topic):
    """Opens (or creates) the event service of a topic, as the Rust stages do."""
    import iceoryx2 as iox2

    return (
        node.service_builder(iox2.ServiceName.new(topic.service_name(namespace)))
        .event()
        .max_notifiers(topic.max_publishers + 2)
        .max_listeners(topic.max_subscribers + 2)
        .open_or_create()
    )


def create_node(name: str):
    """An iceoryx2 node for a script, after removing what dead processes left behind.

    Signal handling by iceoryx2 is disabled: the scripts handle SIGINT/SIGTERM themselves."""
    import iceoryx2 as iox2

    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    cleanup_dead_nodes()
    return (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new(name))
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )


def cleanup_dead_nodes() -> int:
    """Removes the shared memory of dead nodes (killed processes); returns how many."""
    import iceoryx2 as iox2

    cleaned = 0
    try:
        states = iox2.Node.list(iox2.ServiceType.Ipc, iox2.config.global_config())
    except Exception:  # listing is best effort
        return 0
    for state in states:
        # NodeState.Dead wraps a DeadNodeView, exposed as the tuple field `_0`.
        if isinstance(state, iox2.NodeState.Dead):
            try:
                state._0.try_remove_stale_resources()
                cleaned += 1
            except Exception:
                pass
    return cleaned


def check_layout() -> Optional[str]:
    """None when every struct has the Rust size and alignment, else what differs."""
    bad = [
        f"{cls.__name__}: Python {ctypes.sizeof(cls)}/{ctypes.alignment(cls)}, Rust {s}/{a}"
        for cls, (s, a) in RUST_LAYOUT.items()
        if (ctypes.sizeof(cls), ctypes.alignment(cls)) != (s, a)
    ]
    return "; ".join(bad) or None


def main() -> int:
    for cls in RUST_LAYOUT:
        print(
            f"{cls.type_name():26} size {ctypes.sizeof(cls):5} align {ctypes.alignment(cls)}"
        )
    for t in TOPICS.values():
        print(
            f"topic {t.name:9} publishers {t.max_publishers} subscribers {t.max_subscribers:2} "
            f"buffer {t.buffer:3} history {t.history} borrowed {t.borrowed}"
        )
    problem = check_layout()
    if problem:
        print(f"layout mismatch: {problem}")
        return 1
    print("layout matches the Rust structs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
