//! Writing a synthetic sequence as a dataset directory.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use armpose_dataset::{
    DatasetWriter, FrameRecord, Manifest, PoseRecord, RobotRef, Truth, encode_frame,
};
use armpose_robot::Robot;
use nalgebra::Isometry3;
use rayon::prelude::*;

use crate::config::SynthConfig;
use crate::error::SynthError;
use crate::generator::{Generator, SynthFrame};

/// What was written.
#[derive(Debug, Clone)]
pub struct WriteSummary {
    pub dir: PathBuf,
    pub frames: u64,
}

/// A pose as the dataset stores it.
pub fn pose_record(p: &Isometry3<f64>) -> PoseRecord {
    let q = p.rotation;
    PoseRecord {
        translation: [p.translation.x, p.translation.y, p.translation.z],
        rotation_xyzw: [q.i, q.j, q.k, q.w],
    }
}

/// The manifest of a synthetic dataset of `robot` made with `cfg`.
pub fn manifest(robot: &Robot, cfg: &SynthConfig) -> Manifest {
    Manifest {
        format: armpose_dataset::FORMAT.to_string(),
        format_version: armpose_dataset::FORMAT_VERSION,
        robot: RobotRef {
            name: robot.name.clone(),
            hash: robot.table_hash(),
            source: Some(robot.urdf_path.display().to_string()),
        },
        camera: cfg.intrinsics,
        frame_rate_hz: cfg.fps,
        frame_count: 0,
        has_labels: true,
        has_truth: true,
        seed: Some(cfg.seed),
        label_names: robot.parts.parts.iter().map(|p| p.name.clone()).collect(),
        joint_names: robot
            .parts
            .estimated
            .iter()
            .map(|&j| robot.joints[j].name.clone())
            .collect(),
        actuated_joints: robot
            .actuated_names()
            .into_iter()
            .map(String::from)
            .collect(),
        generator: serde_json::to_value(cfg).unwrap_or(serde_json::Value::Null),
    }
}

/// The dataset record of a synthetic frame.
pub fn frame_record(robot: &Robot, f: &SynthFrame) -> FrameRecord {
    let named = |q: &armpose_robot::JointConfig| -> BTreeMap<String, f64> {
        robot
            .actuated
            .iter()
            .zip(&q.0)
            .map(|(&j, &v)| (robot.joints[j].name.clone(), v))
            .collect()
    };
    let names = robot
        .parts
        .estimated
        .iter()
        .map(|&j| robot.joints[j].name.clone());
    FrameRecord {
        seq: f.seq,
        timestamp_s: f.timestamp_s,
        encoders: named(&f.encoders),
        camera_pose: f
            .external_camera
            .then(|| pose_record(&f.recorded_camera_pose)),
        truth: Some(Truth {
            joint_angles: f.truth.to_named(robot),
            joint_positions: names
                .clone()
                .zip(f.joint_positions.iter().copied())
                .collect(),
            visible_pixels: names.zip(f.visible_pixels.iter().copied()).collect(),
            camera_pose: pose_record(&f.camera_pose),
        }),
    }
}

/// Renders `cfg.frames` frames in parallel and writes them, in order, to `out`.
/// `progress` is called with the number of frames written so far.
pub fn write_dataset(
    robot: &Robot,
    cfg: &SynthConfig,
    out: &Path,
    overwrite: bool,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<WriteSummary, SynthError> {
    let generator = Generator::new(robot, cfg.clone())?;
    let manifest = manifest(robot, cfg);
    let mut writer = if overwrite {
        DatasetWriter::create_overwrite(out, manifest)?
    } else {
        DatasetWriter::create(out, manifest)?
    };
    let (w, h) = (cfg.intrinsics.width, cfg.intrinsics.height);
    let chunk = (rayon::current_num_threads() * 2).max(2) as u64;
    let mut done = 0;
    while done < cfg.frames {
        let end = (done + chunk).min(cfg.frames);
        let rendered: Vec<Result<(FrameRecord, armpose_dataset::EncodedFrame), SynthError>> = (done
            ..end)
            .into_par_iter()
            .map(|i| {
                let f = generator.frame(i)?;
                let encoded = encode_frame(w, h, &f.image.depth_mm(), Some(&f.image.labels))?;
                Ok((frame_record(robot, &f), encoded))
            })
            .collect();
        for r in rendered {
            let (record, encoded) = r?;
            writer.write_frame(record, &encoded)?;
            done += 1;
            progress(done);
        }
    }
    let dir = writer.finish()?;
    Ok(WriteSummary { dir, frames: done })
}
