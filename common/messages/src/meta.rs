//! What every frame-derived message carries: sequence, capture time, robot identity, stage trace.

use iceoryx2::prelude::ZeroCopySend;

/// The pipeline's stages, in frame order; indexes into [`Trace`] and [`FrameMeta::skipped`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(usize)]
pub enum StageId {
    Capture = 0,
    Classify = 1,
    Vote = 2,
    Kinematics = 3,
}

impl StageId {
    /// All stages in frame order.
    pub const ALL: [StageId; 4] = [
        StageId::Capture,
        StageId::Classify,
        StageId::Vote,
        StageId::Kinematics,
    ];

    /// The stage's name as used in configs, logs and tables.
    pub fn name(self) -> &'static str {
        match self {
            StageId::Capture => "capture",
            StageId::Classify => "classify",
            StageId::Vote => "vote",
            StageId::Kinematics => "kinematics",
        }
    }

    /// The stage of a name.
    pub fn from_name(name: &str) -> Option<StageId> {
        StageId::ALL.into_iter().find(|s| s.name() == name)
    }
}

/// Per-stage receive and publish times of a frame (nanoseconds since the Unix epoch; 0 = not
/// passed). For capture, "received" is when the frame was acquired or decoded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("armpose::Trace")]
#[repr(C)]
pub struct Trace {
    pub received_ns: [u64; 4],
    pub published_ns: [u64; 4],
}

impl Trace {
    /// Time spent inside `stage` (publish minus receive), if it passed it.
    pub fn stage_ns(&self, stage: StageId) -> Option<u64> {
        let (r, p) = (
            self.received_ns[stage as usize],
            self.published_ns[stage as usize],
        );
        (r != 0 && p >= r).then(|| p - r)
    }

    /// Time from `stage`'s publish to the next stage's receive (the transport hop).
    pub fn hop_ns(&self, from: StageId) -> Option<u64> {
        let i = from as usize;
        if i + 1 >= 4 {
            return None;
        }
        let (p, r) = (self.published_ns[i], self.received_ns[i + 1]);
        (p != 0 && r >= p).then(|| r - p)
    }
}

/// Bits of [`FrameMeta::flags`].
pub mod flags {
    /// `camera_pose` holds the camera's pose in the robot's base frame (an external camera).
    pub const CAMERA_POSE_KNOWN: u32 = 1;
    /// The source runs in lockstep (sends frame n+1 once the pose of frame n arrived).
    pub const LOCKSTEP: u32 = 2;
}

/// The header of every frame-derived message.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("armpose::FrameMeta")]
#[repr(C)]
pub struct FrameMeta {
    /// [`crate::FORMAT_VERSION`] of the writer.
    pub version: u32,
    /// [`flags`] bits.
    pub flags: u32,
    /// The source's frame sequence number.
    pub seq: u64,
    /// The depth frame's sensor time, nanoseconds since the Unix epoch: when a live sensor
    /// captured it, or its recorded time for a replay (rebased onto the wall clock at the
    /// replay's first frame). Encoder readings are matched to it; latency is measured from the
    /// capture stage's trace stamp instead ([`FrameMeta::published_at_source_ns`]).
    pub capture_time_ns: u64,
    /// The robot's identity: [`robot_hash_u64`] of its table hash (0 = not stated).
    pub robot_hash: u64,
    /// Per-stage receive and publish times.
    pub trace: Trace,
    /// Per stage, the input frames it has skipped so far (it works on the newest).
    pub skipped: [u32; 4],
    /// Camera pose in the robot base frame when known: translation xyz (m), rotation xyzw.
    pub camera_pose: [f64; 7],
}

impl FrameMeta {
    /// A fresh header for frame `seq` captured at `capture_time_ns`.
    pub fn new(seq: u64, capture_time_ns: u64, robot_hash: u64) -> Self {
        FrameMeta {
            version: crate::FORMAT_VERSION,
            seq,
            capture_time_ns,
            robot_hash,
            camera_pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            ..Default::default()
        }
    }

    /// Frames skipped by the stages this message passed (what a receiver's sequence gaps owe to
    /// its upstream rather than to itself).
    pub fn upstream_skipped(&self) -> u64 {
        self.skipped.iter().map(|&s| s as u64).sum()
    }

    /// The sequence number and upstream skips, as inputs track them.
    pub fn seq_key(&self) -> (u64, u64) {
        (self.seq, self.upstream_skipped())
    }

    /// Wall-clock time at which the capture stage took the frame from its source (the trace's
    /// capture stamp; the sensor time for a source that does not stamp its trace): where the
    /// pipeline's latency starts.
    pub fn published_at_source_ns(&self) -> u64 {
        match self.trace.received_ns[StageId::Capture as usize] {
            0 => self.capture_time_ns,
            t => t,
        }
    }

    /// The camera pose, when the source stated it.
    pub fn camera_pose(&self) -> Option<[f64; 7]> {
        (self.flags & flags::CAMERA_POSE_KNOWN != 0).then_some(self.camera_pose)
    }
}

/// Nanoseconds since the Unix epoch: the pipeline's common clock across processes.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// The robot identity carried in messages: the first 16 hex digits of the robot's table hash
/// (SHA-256 of its joint and part tables) as a number; 0 when the hash is not hex.
pub fn robot_hash_u64(table_hash: &str) -> u64 {
    table_hash
        .get(..16)
        .and_then(|h| u64::from_str_radix(h, 16).ok())
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hash_prefix_is_parsed_and_bad_hash_is_zero() {
        assert_eq!(robot_hash_u64("00000000000000ffab"), 255);
        assert_eq!(robot_hash_u64("xyz"), 0);
        assert_eq!(robot_hash_u64("zzzzzzzzzzzzzzzzzz"), 0);
    }

    #[test]
    fn trace_spans_need_both_ends() {
        let mut t = Trace::default();
        assert_eq!(t.stage_ns(StageId::Classify), None);
        t.received_ns[1] = 100;
        t.published_ns[1] = 350;
        t.published_ns[0] = 90;
        assert_eq!(t.stage_ns(StageId::Classify), Some(250));
        assert_eq!(t.hop_ns(StageId::Capture), Some(10));
        assert_eq!(t.hop_ns(StageId::Classify), None);
        assert_eq!(t.hop_ns(StageId::Kinematics), None);
        assert_eq!(StageId::from_name("vote"), Some(StageId::Vote));
    }
}
