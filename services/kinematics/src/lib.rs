//! `armpose-kinematics`: corrects the encoder pose of each frame with the image (DESIGN.md steps
//! 6-6c): the joint-estimate correction from the encoders, then the dense fit of the robot model
//! to the frame's depth pixels, then, over frames, the encoders' bias ([`armpose_fit`], the code
//! `armpose eval` scores). It publishes the corrected angles, the encoder angles, the corrected
//! pose's joint positions in the camera frame, the learned bias and a status that says which step
//! the pose comes from. Encoder readings are matched to a frame by capture time (interpolated
//! between the readings around it), not by sequence number: a robot driver publishes them at its
//! own rate. The depth frame and the labels are matched to the joint estimates by sequence number.

mod encoders;
mod frames;

use std::time::{Duration, Instant};

use armpose_fit::{
    DepthImage, EstimatorParams, FrameInput, LabelGrid, Mode, PoseEstimator, Source,
};
use armpose_messages::{
    DepthHeader, EncoderReading, FORMAT_VERSION, JointEstimates, LabelHeader, LabelPixel, Pose,
    PoseStatus, Stage, now_ns, topics,
};
use armpose_robot::{CorrectParams, Forward, JointConfig};
use armpose_stage::{ConfigError, FitArgs, Ports, StageArgs};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use encoders::EncoderHistory;
use frames::FrameRing;

/// How far the correction goes.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeArg {
    /// The joint-estimate correction only (the paper's step 6).
    Votes,
    /// Then the dense fit to the depth pixels, frame by frame.
    Dense,
    /// Then the dense fit with the encoders' bias learned over frames.
    Tracked,
}

impl From<ModeArg> for Mode {
    fn from(m: ModeArg) -> Mode {
        match m {
            ModeArg::Votes => Mode::Votes,
            ModeArg::Dense => Mode::Dense,
            ModeArg::Tracked => Mode::Tracked,
        }
    }
}

/// Corrects the encoder pose with the joint estimates and the depth pixels.
#[derive(clap::Parser, Debug)]
#[command(name = "armpose-kinematics", version)]
pub struct Args {
    #[command(flatten)]
    stage: StageArgs,
    /// Iterations of the joint-estimate correction at most.
    #[arg(long, default_value_t = 30)]
    max_iterations: u32,
    /// Prior on the encoders' error, degrees (smaller trusts the encoders more).
    #[arg(long, default_value_t = CorrectParams::default().prior_sigma_rad.to_degrees())]
    encoder_sigma_deg: f64,
    /// Expected error of a joint estimate, metres (the estimates' weight against the encoders;
    /// the launcher passes the one stored in the pipeline's forest; given twice, the last wins).
    #[arg(long, default_value_t = CorrectParams::default().position_sigma_m, overrides_with = "position_sigma")]
    position_sigma: f64,
    /// Use an encoder reading at most this far (seconds) from the frame's capture time.
    #[arg(long, default_value_t = 0.25)]
    max_encoder_gap: f64,
    /// How far the correction goes.
    #[arg(long, value_enum, default_value_t = ModeArg::Tracked)]
    mode: ModeArg,
    #[command(flatten)]
    fit: FitArgs,
}

/// The camera pose a frame states, if any.
fn camera_of(meta: &armpose_messages::FrameMeta) -> Option<Isometry3<f64>> {
    meta.camera_pose().map(|a| {
        Isometry3::from_parts(
            Translation3::new(a[0], a[1], a[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(a[6], a[3], a[4], a[5])),
        )
    })
}

/// A depth header whose size and intrinsics a frame can be fitted with.
fn plausible_depth(h: &DepthHeader, len: usize) -> Result<(), String> {
    if h.width == 0 || h.height == 0 || (h.width as usize * h.height as usize) != len {
        return Err(format!(
            "{len} depth values for a {}x{} frame",
            h.width, h.height
        ));
    }
    let k = [h.fx, h.fy, h.cx, h.cy];
    if !k.iter().all(|v| v.is_finite()) || h.fx <= 0.0 || h.fy <= 0.0 {
        return Err(format!(
            "implausible intrinsics fx {} fy {} cx {} cy {}",
            h.fx, h.fy, h.cx, h.cy
        ));
    }
    Ok(())
}

/// Runs the stage until Ctrl-C, SIGTERM or (for a finite source) its end.
pub fn run(args: Args) -> anyhow::Result<()> {
    let armpose_stage::StageStart {
        shutdown,
        robot,
        robot_id,
    } = args.stage.start()?;
    let mode: Mode = args.mode.into();
    let mut params = EstimatorParams {
        mode,
        votes: CorrectParams {
            max_iterations: args.max_iterations,
            prior_sigma_rad: args.encoder_sigma_deg.to_radians(),
            position_sigma_m: args.position_sigma,
            ..CorrectParams::default()
        },
        ..EstimatorParams::default()
    };
    args.fit.apply(&mut params);
    // Subscribed first, so that frames published while the grids are built wait in the buffers.
    let ports = Ports::new("armpose-kinematics", &args.stage.namespace)?;
    let joints = ports.input::<JointEstimates>(topics::JOINTS, |m| m.meta.seq_key())?;
    let enc_in = ports.input::<EncoderReading>(topics::ENCODERS, |e| (e.seq, 0))?;
    let dense = mode != Mode::Votes;
    let depth_in = dense
        .then(|| ports.slice_input::<u16, DepthHeader>(topics::DEPTH, |h| h.meta.seq_key()))
        .transpose()?;
    let labels_in = dense
        .then(|| ports.slice_input::<LabelPixel, LabelHeader>(topics::LABELS, |h| h.meta.seq_key()))
        .transpose()?;
    let output = ports.output::<Pose>(topics::POSE)?;
    let t_setup = Instant::now();
    let mut estimator = PoseEstimator::new(&robot, params).map_err(|e| {
        ConfigError::new(format!(
            "setting up the kinematics of '{}': {e}",
            robot.name
        ))
    })?;
    tracing::info!(
        "correction: {} (set up in {:.2} s)",
        mode.as_str(),
        t_setup.elapsed().as_secs_f64()
    );

    let n_act = robot.actuated.len();
    let n_est = robot.parts.estimated.len();
    let mut history = EncoderHistory::new(512, (args.max_encoder_gap * 1e9) as u64);
    // Buffers kept across frames, so that a frame does not allocate.
    let mut depths: FrameRing<u16> = FrameRing::new(4);
    let mut label_grids: FrameRing<u8> = FrameRing::new(4);
    let mut encoders = vec![0.0; n_act];
    let mut theta0 = JointConfig(Vec::with_capacity(n_act));
    let mut estimate = PoseEstimator::empty_estimate(&robot);
    let mut fk = Forward::for_robot(&robot);
    let mut points: Vec<[f64; 3]> = Vec::with_capacity(n_est);
    // The last corrected angles (empty before the first correction).
    let mut last_corrected: Vec<f64> = Vec::with_capacity(n_act);
    let mut observations = vec![None; n_est];
    let mut status = armpose_stage::StageStatus::new("corrected", args.stage.status_every);
    let mut errors_logged = 0u32;
    let (mut foreign, mut foreign_encoders, mut bad_depth, mut missing) = (
        armpose_stage::SkipLog::default(),
        armpose_stage::SkipLog::default(),
        armpose_stage::SkipLog::default(),
        armpose_stage::SkipLog::default(),
    );
    let mut listeners = vec![joints.listener(), enc_in.listener()];
    if let (Some(d), Some(l)) = (&depth_in, &labels_in) {
        listeners.push(d.listener());
        listeners.push(l.listener());
    }
    ports.run(&shutdown, &listeners, Duration::from_millis(200), |_| {
        enc_in.drain(|e| {
            if let Err(err) = robot_id.check("an encoder reading", e.robot_hash) {
                foreign_encoders.skip(err);
            } else if e.version == FORMAT_VERSION && e.n_joints as usize == n_act {
                history.push(e.time_ns, &e.angles[..n_act]);
            }
        })?;
        if let Some(d) = &depth_in {
            d.drain(|h, values| {
                if let Err(e) = robot_id.check("the depth frame", h.meta.robot_hash) {
                    bad_depth.skip(format_args!("frame {}: {e}", h.meta.seq));
                } else if h.meta.version != FORMAT_VERSION {
                    bad_depth.skip(format_args!(
                        "frame {}: message format {} (expected {FORMAT_VERSION})",
                        h.meta.seq, h.meta.version
                    ));
                } else if let Err(e) = plausible_depth(h, values.len()) {
                    bad_depth.skip(format_args!("frame {}: {e}; no dense fit for it", h.meta.seq));
                } else {
                    depths.keep(
                        h.meta.seq,
                        h.width,
                        h.height,
                        [h.fx, h.fy, h.cx, h.cy],
                        values.iter().copied(),
                    );
                }
            })?;
        }
        if let Some(l) = &labels_in {
            l.drain(|h, values| {
                if h.meta.version == FORMAT_VERSION
                    && h.stride > 0
                    && (h.width as usize * h.height as usize) == values.len()
                {
                    label_grids.keep(
                        h.meta.seq,
                        h.width,
                        h.height,
                        [h.stride as f64, 0.0, 0.0, 0.0],
                        values.iter().map(|p| p.label),
                    );
                }
            })?;
        }
        if let Some(sample) = joints.newest()? {
            let received = now_ns();
            let t0 = Instant::now();
            let est = *sample.payload();
            drop(sample);
            if let Err(e) = robot_id.check("the joint estimates", est.meta.robot_hash) {
                foreign.skip(format_args!("frame {}: {e}", est.meta.seq));
                return Ok(true);
            }
            if est.meta.version != FORMAT_VERSION || est.n_joints as usize != n_est {
                tracing::error!(
                    "frame {}: joint estimates (format {}, {} joints) do not fit robot '{}' ({n_est}); skipped",
                    est.meta.seq, est.meta.version, est.n_joints, robot.name
                );
                return Ok(true);
            }
            armpose_stage::frames::joint_observations(&est, &mut observations);
            let mut pose = Pose {
                meta: est.meta,
                n_joints: n_act as u32,
                n_points: n_est as u32,
                ..Default::default()
            };
            let camera = camera_of(&est.meta);
            match history.at_into(est.meta.capture_time_ns, &mut theta0) {
                Some(time) => {
                    pose.encoder_time_ns = time;
                    pose.encoders[..n_act].copy_from_slice(&theta0.0);
                    encoders.copy_from_slice(&theta0.0);
                    let seq = est.meta.seq;
                    let depth = depths.get(seq).map(|d| DepthImage {
                        width: d.width,
                        height: d.height,
                        fx: d.params[0],
                        fy: d.params[1],
                        cx: d.params[2],
                        cy: d.params[3],
                        depth_mm: &d.values,
                    });
                    let labels = label_grids.get(seq).map(|l| LabelGrid {
                        width: l.width,
                        height: l.height,
                        stride: l.params[0] as u32,
                        labels: &l.values,
                    });
                    if dense && (depth.is_none() || labels.is_none()) {
                        missing.skip(format_args!(
                            "frame {seq}: its {} had not arrived with its joint estimates: no dense fit for it",
                            if depth.is_none() { "depth" } else { "labels" }
                        ));
                    }
                    let input = FrameInput {
                        seq,
                        time_ns: est.meta.capture_time_ns,
                        encoders: &encoders,
                        estimates: &observations,
                        depth,
                        labels,
                        camera_pose: camera.as_ref(),
                    };
                    match estimator.estimate_into(&robot, &input, &mut estimate) {
                        Ok(()) => {
                            let e = &estimate;
                            if let Some(why) = &e.dense_skipped {
                                bad_depth.skip(format_args!("frame {}: no dense fit: {why}", est.meta.seq));
                            }
                            pose.corrected[..n_act].copy_from_slice(&e.config.0);
                            pose.residual_m = e.votes.residual_m as f32;
                            pose.iterations = e.votes.iterations;
                            pose.used = e.votes.used as u32;
                            pose.status = match e.source {
                                Source::Dense => PoseStatus::Converged,
                                Source::Votes => PoseStatus::EstimatesOnly,
                                Source::Encoders => PoseStatus::Encoders,
                            } as u32;
                            if e.dense_ran {
                                pose.dense_rms_m = e.dense.rms_m.min(f64::from(f32::MAX)) as f32;
                                pose.dense_inliers = e.dense.inlier_fraction as f32;
                            }
                            if let Some(c) = &e.camera_pose {
                                pose.meta.camera_pose = armpose_stage::frames::isometry_array(c);
                            }
                            pose.bias[..n_act].copy_from_slice(&e.bias);
                            pose.bias_sigma[..n_act].copy_from_slice(&e.bias_sigma);
                            match armpose_robot::joint_positions_in_camera_into(
                                &robot, &e.config, e.camera_pose.as_ref().or(camera.as_ref()), &mut fk, &mut points,
                            ) {
                                Ok(()) => {
                                    for (o, p) in pose.points.iter_mut().zip(&points) {
                                        *o = [p[0] as f32, p[1] as f32, p[2] as f32];
                                    }
                                }
                                Err(e) => tracing::warn!("frame {}: joint positions: {e}", est.meta.seq),
                            }
                            last_corrected.clear();
                            last_corrected.extend_from_slice(&e.config.0);
                        }
                        Err(e) => {
                            if errors_logged < 10 {
                                tracing::error!("frame {}: correction failed: {e}", est.meta.seq);
                                errors_logged += 1;
                            }
                            pose.corrected[..n_act].copy_from_slice(&theta0.0);
                            pose.status = PoseStatus::Encoders as u32;
                        }
                    }
                }
                None => {
                    if errors_logged < 10 {
                        tracing::warn!(
                            "frame {}: no encoder reading within {} s of its capture time",
                            est.meta.seq, args.max_encoder_gap
                        );
                        errors_logged += 1;
                    }
                    if last_corrected.len() == n_act {
                        pose.corrected[..n_act].copy_from_slice(&last_corrected);
                    }
                    pose.status = PoseStatus::NoEncoders as u32;
                }
            }
            pose.meta.trace.received_ns[Stage::Kinematics as usize] = received;
            pose.meta.skipped[Stage::Kinematics as usize] = joints.counts().1 as u32;
            pose.meta.trace.published_ns[Stage::Kinematics as usize] = now_ns();
            output.send(&pose)?;
            status.frame_done(t0);
        }
        status.maybe_log(joints.counts());
        Ok(true)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn the_last_position_scale_given_wins() {
        let a = Args::try_parse_from([
            "armpose-kinematics",
            "--position-sigma",
            "0.025",
            "--position-sigma",
            "0.04",
        ])
        .unwrap();
        assert_eq!(a.position_sigma, 0.04);
        let a = Args::try_parse_from(["armpose-kinematics"]).unwrap();
        assert_eq!(a.position_sigma, CorrectParams::default().position_sigma_m);
    }
}
