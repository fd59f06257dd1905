//! `armpose export`: a dataset as a ROS 2 recording (MCAP) — depth images, camera info, the
//! encoders as joint states, an external camera's pose on `/tf`, the ground truth on its own
//! topic and the robot's URDF — that `--source mcap` replays as the folder replays.

use std::path::PathBuf;

use anyhow::Context;
use armpose_dataset::Dataset;
use armpose_ros2::msg::{Header, JointState, StringMsg, TfMessage, Time, TransformStamped};
use armpose_ros2::{RecordingWriter, convert, topics};
use clap::Args;

/// Arguments of `armpose export`.
#[derive(Args)]
pub struct ExportArgs {
    /// The dataset directory to export.
    #[arg(long)]
    data: PathBuf,
    /// The MCAP file to write.
    #[arg(long)]
    out: PathBuf,
    /// The robot (default: the one the dataset shows).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Replace an existing file.
    #[arg(long)]
    overwrite: bool,
}

pub fn run(args: ExportArgs) -> anyhow::Result<()> {
    crate::output::refuse_existing(&args.out, args.overwrite)?;
    let dataset =
        Dataset::open(&args.data).with_context(|| format!("opening {}", args.data.display()))?;
    let manifest = dataset.manifest().clone();
    let robot = crate::robot_arg::for_dataset(args.robot.as_ref(), &manifest, &args.data)?;
    // The images' frame: the robot's camera link, or for a frame whose camera pose the dataset
    // states (an external camera), a frame of its own that /tf places.
    let robot_camera = robot.camera_link.map(|l| robot.links[l].name.clone());
    let base = robot.links[robot.root].name.clone();
    let mut w = RecordingWriter::create(&args.out)?;
    let mut description = w.channel::<StringMsg>(topics::ROBOT_DESCRIPTION, true)?;
    let mut depth = w.channel(topics::DEPTH, false)?;
    let mut info = w.channel(topics::CAMERA_INFO, false)?;
    let mut encoders = w.channel::<JointState>(topics::ENCODERS, false)?;
    let mut tf = w.channel::<TfMessage>(topics::TF, false)?;
    let mut truth = w.channel::<StringMsg>(topics::TRUTH, false)?;
    w.write(
        &mut description,
        &StringMsg {
            data: crate::robot_arg::urdf_text(&robot)?,
        },
        topics::DATASET_EPOCH_NS,
    )?;
    let progress = crate::progress::frames_bar(dataset.len() as u64, "exporting");
    let mut skipped = 0usize;
    for i in 0..dataset.len() {
        let frame = match dataset.frame(i) {
            Ok(f) => f,
            Err(e) => {
                tracing::error!("skipping a frame that cannot be read: {e}");
                skipped += 1;
                continue;
            }
        };
        let r = &frame.record;
        let t = topics::DATASET_EPOCH_NS + (r.timestamp_s.max(0.0) * 1e9).round() as u64;
        let camera_frame = match (&r.camera_pose, &robot_camera) {
            (None, Some(link)) => link.clone(),
            _ => topics::EXTERNAL_CAMERA_FRAME.to_string(),
        };
        let header = Header {
            stamp: Time::from_ns(t),
            frame_id: camera_frame,
        };
        if let Some(p) = &r.camera_pose {
            let [x, y, z] = p.translation;
            let [qx, qy, qz, qw] = p.rotation_xyzw;
            let ts = TransformStamped {
                header: Header {
                    stamp: Time::from_ns(t),
                    frame_id: base.clone(),
                },
                child_frame_id: topics::EXTERNAL_CAMERA_FRAME.into(),
                transform: armpose_ros2::msg::Transform {
                    translation: armpose_ros2::msg::Vector3 { x, y, z },
                    rotation: armpose_ros2::msg::Quaternion {
                        x: qx,
                        y: qy,
                        z: qz,
                        w: qw,
                    },
                },
            };
            w.write(
                &mut tf,
                &TfMessage {
                    transforms: vec![ts],
                },
                t,
            )?;
        }
        w.write(
            &mut encoders,
            &JointState {
                header: Header {
                    stamp: Time::from_ns(t),
                    frame_id: String::new(),
                },
                name: r.encoders.keys().cloned().collect(),
                position: r.encoders.values().copied().collect(),
                ..Default::default()
            },
            t,
        )?;
        w.write(
            &mut info,
            &convert::camera_info(header.clone(), &manifest.camera),
            t,
        )?;
        if let Some(truth_record) = &r.truth {
            w.write(
                &mut truth,
                &StringMsg {
                    data: serde_json::to_string(truth_record)?,
                },
                t,
            )?;
        }
        let (cw, ch) = (manifest.camera.width, manifest.camera.height);
        w.write(
            &mut depth,
            &convert::depth_image(header, cw, ch, &frame.depth_mm),
            t,
        )?;
        progress.inc(1);
    }
    progress.finish_and_clear();
    let n = w.messages();
    w.finish()?;
    if skipped > 0 {
        tracing::warn!("{skipped} frames could not be read and are not in the recording");
    }
    eprintln!(
        "wrote {} ({} frames, {n} messages)",
        args.out.display(),
        dataset.len() - skipped
    );
    Ok(())
}
