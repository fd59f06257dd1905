//! Shared test data: a small deterministic dataset with truth and labels.
#![allow(
    dead_code,
    reason = "each test binary uses its own share of the helpers"
)]

use std::collections::BTreeMap;
use std::path::Path;

use armpose_dataset::{
    DatasetWriter, FrameRecord, Intrinsics, Manifest, PoseRecord, RobotRef, Truth, encode_frame,
};

pub const W: u32 = 64;
pub const H: u32 = 48;
pub const N: usize = (W * H) as usize;
pub const JOINTS: [&str; 3] = ["shoulder", "elbow", "wrist"];
pub const PARTS: [&str; 3] = ["upper_arm", "forearm", "hand"];

/// Deterministic pseudo-random numbers (splitmix64).
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [-1, 1).
    pub fn f(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

pub fn manifest(has_labels: bool, has_truth: bool) -> Manifest {
    let mut m = Manifest::new(
        RobotRef {
            name: "panda".into(),
            hash: "1234abcd".repeat(8),
            source: Some("models/panda.urdf".into()),
        },
        Intrinsics {
            width: W,
            height: H,
            fx: 50.0,
            fy: 50.0,
            cx: 31.5,
            cy: 23.5,
        },
        30.0,
    );
    m.has_labels = has_labels;
    m.has_truth = has_truth;
    m.seed = Some(42);
    m.label_names = PARTS.iter().map(|s| s.to_string()).collect();
    m.joint_names = JOINTS.iter().map(|s| s.to_string()).collect();
    m.generator =
        serde_json::json!({ "noise": { "sigma_mm": 1.5 }, "frames": 3, "scene": "table" });
    m
}

pub struct TestFrame {
    pub record: FrameRecord,
    pub depth: Vec<u16>,
    pub labels: Vec<u8>,
}

pub fn make_frame(seq: u64, rng: &mut Rng) -> TestFrame {
    let pose = |rng: &mut Rng| PoseRecord {
        translation: [rng.f(), rng.f(), rng.f() + 1.5],
        rotation_xyzw: [rng.f() * 0.1, rng.f() * 0.1, rng.f() * 0.1, 0.98],
    };
    let encoders: BTreeMap<String, f64> = JOINTS
        .iter()
        .map(|j| (j.to_string(), rng.f() * 3.0))
        .collect();
    let truth = Truth {
        joint_angles: JOINTS
            .iter()
            .map(|j| (j.to_string(), rng.f() * 3.0))
            .collect(),
        joint_positions: JOINTS
            .iter()
            .map(|j| (j.to_string(), [rng.f(), rng.f(), rng.f() + 1.0]))
            .collect(),
        visible_pixels: JOINTS
            .iter()
            .map(|j| (j.to_string(), (rng.next_u64() % 500) as u32))
            .collect(),
        camera_pose: pose(rng),
    };
    let record = FrameRecord {
        seq,
        timestamp_s: seq as f64 / 30.0,
        encoders,
        camera_pose: Some(pose(rng)),
        truth: Some(truth),
    };
    let depth = (0..N).map(|_| (rng.next_u64() % 4000) as u16).collect();
    let labels = (0..N).map(|_| (rng.next_u64() % 6) as u8).collect();
    TestFrame {
        record,
        depth,
        labels,
    }
}

pub fn make_frames(count: u64) -> Vec<TestFrame> {
    let mut rng = Rng(7);
    (0..count).map(|seq| make_frame(seq, &mut rng)).collect()
}

/// Writes `frames` as a dataset with labels and truth into `dir`.
pub fn write_dataset(dir: &Path, frames: &[TestFrame]) {
    let mut w = DatasetWriter::create(dir, manifest(true, true)).expect("create");
    for f in frames {
        let enc = encode_frame(W, H, &f.depth, Some(&f.labels)).expect("encode");
        w.write_frame(f.record.clone(), &enc).expect("write_frame");
    }
    w.finish().expect("finish");
}
