//! `armpose record`: a consumer that writes the live depth, encoder and truth topics as a dataset
//! directory (the foundation's format) that `capture --source replay` can play back, or (with
//! `--format mcap`) the pipeline's frames and results as a ROS 2 recording (`record_mcap`).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use armpose_dataset::{DatasetWriter, FrameRecord, Manifest, RobotRef, encode_frame};
use armpose_messages::{DepthHeader, EncoderReading, Truth, topics};
use armpose_stage::{Ports, Shutdown, frames};
use clap::Args;

/// What `armpose record` writes.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// A dataset directory (depth, encoders, truth) that `--source replay` plays back.
    Dataset,
    /// A ROS 2 recording (MCAP): depth, camera info, labels, joint estimates, the corrected pose
    /// and the encoders, `/tf` of the corrected robot and the robot's URDF.
    Mcap,
}

/// Arguments of `armpose record`.
#[derive(Args)]
pub struct RecordArgs {
    /// The dataset directory, or the `.mcap` file, to write.
    #[arg(long)]
    out: PathBuf,
    /// What to write.
    #[arg(long, value_enum, default_value_t = Format::Dataset)]
    format: Format,
    /// Namespace of the pipeline.
    #[arg(long, env = "ARMPOSE_NAMESPACE", default_value = armpose_messages::DEFAULT_NAMESPACE)]
    namespace: String,
    /// The robot of the pipeline (default: the default robot).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// End after this many frames (mcap: frames written with their pose).
    #[arg(long)]
    frames: Option<u64>,
    /// End after this many seconds.
    #[arg(long, value_parser = armpose_stage::values::positive)]
    seconds: Option<f64>,
    /// Replace an existing directory.
    #[arg(long)]
    overwrite: bool,
}

pub fn run(args: RecordArgs) -> anyhow::Result<()> {
    let robot = crate::robot_arg::load(args.robot.as_ref())?;
    if args.format == Format::Mcap {
        crate::output::refuse_existing(&args.out, args.overwrite)?;
        return crate::record_mcap::run(
            &args.out,
            &args.namespace,
            &robot,
            args.frames,
            args.seconds,
        );
    }
    let robot_id = frames::RobotId::of(&robot);
    let shutdown = Shutdown::install()?;
    let ports = Ports::new("armpose-record", &args.namespace)?;
    let depth = ports.slice_input::<u16, DepthHeader>(topics::DEPTH, |h| h.meta.seq_key())?;
    let encoders = ports.input::<EncoderReading>(topics::ENCODERS, |e| (e.seq, 0))?;
    let truth = ports.input::<Truth>(topics::TRUTH, |t| t.meta.seq_key())?;
    let mut writer: Option<DatasetWriter> = None;
    let mut last_enc: BTreeMap<u64, EncoderReading> = BTreeMap::new();
    let mut truths: BTreeMap<u64, Truth> = BTreeMap::new();
    let mut first_ns = None;
    let start = Instant::now();
    let mut written = 0u64;
    let done = |n: u64| {
        args.frames.is_some_and(|f| n >= f)
            || args
                .seconds
                .is_some_and(|s| start.elapsed().as_secs_f64() >= s)
    };
    eprintln!(
        "recording {}/{{depth,encoders,truth}} to {}",
        args.namespace,
        args.out.display()
    );
    let mut foreign = armpose_stage::SkipLog::default();
    ports.run(
        &shutdown,
        &[depth.listener(), encoders.listener(), truth.listener()],
        Duration::from_millis(100),
        |_| {
            encoders.drain(|e| {
                last_enc.insert(e.time_ns, *e);
                while last_enc.len() > 512 {
                    last_enc.pop_first();
                }
            })?;
            truth.drain(|t| {
                truths.insert(t.meta.seq, *t);
                while truths.len() > 512 {
                    truths.pop_first();
                }
            })?;
            if let Some(s) = depth.newest()? {
                let h = *s.user_header();
                if let Err(e) = robot_id.check("the depth frame", h.meta.robot_hash) {
                    foreign.skip(format_args!("frame {}: {e}; not recorded", h.meta.seq));
                    return Ok(true);
                }
                let t0 = *first_ns.get_or_insert(h.meta.capture_time_ns);
                // The encoder reading nearest the capture time.
                let enc = last_enc
                    .range(..=h.meta.capture_time_ns)
                    .next_back()
                    .or_else(|| last_enc.range(h.meta.capture_time_ns..).next())
                    .map(|(_, e)| *e);
                let Some(enc) = enc else {
                    tracing::warn!("frame {}: no encoder reading yet; not recorded", h.meta.seq);
                    return Ok(!done(written));
                };
                let t = truths.get(&h.meta.seq).copied();
                let w = match writer.as_mut() {
                    Some(w) => w,
                    None => {
                        let camera = frames::camera_of(&h);
                        let mut m = Manifest::new(
                            RobotRef {
                                name: robot.name.clone(),
                                hash: robot.table_hash(),
                                source: Some(robot.urdf_path.display().to_string()),
                            },
                            camera,
                            30.0,
                        );
                        m.has_truth = t.is_some();
                        m.actuated_joints = robot
                            .actuated_names()
                            .into_iter()
                            .map(String::from)
                            .collect();
                        m.joint_names = robot
                            .parts
                            .estimated
                            .iter()
                            .map(|&j| robot.joints[j].name.clone())
                            .collect();
                        let w = if args.overwrite {
                            DatasetWriter::create_overwrite(&args.out, m)
                        } else {
                            DatasetWriter::create(&args.out, m)
                        }
                        .with_context(|| format!("creating {}", args.out.display()))?;
                        writer.insert(w)
                    }
                };
                let has_truth = w.manifest().has_truth;
                if has_truth && t.is_none() {
                    tracing::warn!("frame {}: no truth arrived; not recorded", h.meta.seq);
                    return Ok(!done(written));
                }
                let record = FrameRecord {
                    seq: w.next_seq(),
                    timestamp_s: (h.meta.capture_time_ns - t0) as f64 * 1e-9,
                    encoders: frames::named_joints(&robot, &enc.angles),
                    camera_pose: h
                        .meta
                        .camera_pose()
                        .map(|a| armpose_dataset::PoseRecord::from_array(&a)),
                    truth: if has_truth {
                        t.map(|t| armpose_capture::records::truth_record(&robot, &t))
                    } else {
                        None
                    },
                };
                let encoded = encode_frame(h.width, h.height, s.payload(), None)?;
                w.write_frame(record, &encoded)?;
                written += 1;
            }
            Ok(!done(written))
        },
    )?;
    match writer {
        Some(w) => {
            let dir = w.finish()?;
            eprintln!("recorded {written} frames to {}", dir.display());
        }
        None => eprintln!("no frame arrived; nothing recorded"),
    }
    Ok(())
}
