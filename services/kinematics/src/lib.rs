//! `armpose-kinematics`: corrects the encoder pose of each frame with the image: the
//! joint-estimate correction from the encoders, then the dense fit of the robot model
//! to the frame's depth pixels, then, over frames, the encoders' bias ([`armpose_fit`], the code
//! `armpose eval` scores). It publishes the corrected angles, the encoder angles, the corrected
//! pose's joint positions in the camera frame, the learned bias and a status that says which step
//! the pose comes from. Encoder readings are matched to a frame by capture time (interpolated
//! between the readings around it), not by sequence number: a robot driver publishes them at its
//! own rate. The depth frame and the labels are matched to the joint estimates by sequence number.

mod encoders;
mod fit_args;
mod frames;

pub use fit_args::FitArgs;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use armpose_fit::{
    DepthImage, EstimatorParams, FrameInput, LabelGrid, Mode, PoseEstimator, Source,
};
use armpose_messages::{
    DepthHeader, EncoderReading, FORMAT_VERSION, JointEstimates, LabelHeader, LabelPixel, Pose,
    PoseStatus, RobotInfo, StageId, topics,
};
use armpose_robot::{CorrectParams, Forward, JointConfig};
use armpose_stage::iceoryx2::prelude::ipc;
use armpose_stage::iceoryx2::sample::Sample;
use armpose_stage::values::positive;
use armpose_stage::{
    ConfigError, Frame, Input, Outcome, Output, Ports, Runner, SkipLog, SliceInput, Stage,
    StageArgs,
};
use nalgebra::Isometry3;

use encoders::EncoderHistory;
use frames::{FrameRing, GridSize};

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
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..=10_000))]
    max_iterations: u32,
    /// Prior on the encoders' error, degrees (smaller trusts the encoders more).
    #[arg(long, default_value_t = CorrectParams::default().prior_sigma_rad.to_degrees(),
          value_parser = positive)]
    encoder_sigma_deg: f64,
    /// The pipeline's forest (default: the shipped forest), read for the position scale that
    /// `armpose tune-votes` stored in it.
    #[arg(long)]
    forest: Option<PathBuf>,
    /// Expected error of a joint estimate, metres (the estimates' weight against the encoders;
    /// default: the one stored in the forest, else the correction's default; given twice, the last wins).
    #[arg(long, overrides_with = "position_sigma", value_parser = positive)]
    position_sigma: Option<f64>,
    /// Use an encoder reading at most this far (seconds) from the frame's capture time.
    #[arg(long, default_value_t = 0.25, value_parser = positive)]
    max_encoder_gap: f64,
    /// How far the correction goes.
    #[arg(long, value_enum, default_value_t = ModeArg::Tracked)]
    mode: ModeArg,
    #[command(flatten)]
    fit: FitArgs,
}

/// The position scale: `--position-sigma`, else the forest's, else the default.
fn position_sigma(args: &Args) -> anyhow::Result<f64> {
    if let Some(s) = args.position_sigma {
        return Ok(s);
    }
    armpose_models::position_sigma(args.forest.as_deref())
        .map_err(|e| ConfigError::new(format!("reading the forest's position scale: {e}")))
}

/// The camera pose a frame states, if any.
fn camera_of(meta: &armpose_messages::FrameMeta) -> Option<Isometry3<f64>> {
    meta.camera_pose()
        .map(|a| armpose_robot::spatial::pose_from_array(&a))
}

/// Runs the stage until Ctrl-C, SIGTERM or (for a finite source) its end.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (shutdown, robot, robot_id) = args
        .stage
        .start(armpose_models::default_robot)?
        .into_parts();
    let mode: Mode = args.mode.into();
    let mut params = EstimatorParams {
        mode,
        votes: CorrectParams {
            max_iterations: args.max_iterations,
            prior_sigma_rad: args.encoder_sigma_deg.to_radians(),
            position_sigma_m: position_sigma(&args)?,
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
    let robot_out = ports.output::<RobotInfo>(topics::ROBOT)?;
    let joint_names: Vec<&str> = robot
        .actuated
        .iter()
        .map(|&j| robot.joints[j].name.as_str())
        .collect();
    let robot_info =
        RobotInfo::new(&robot.name, &robot.table_hash(), &joint_names).ok_or_else(|| {
            ConfigError::new(format!(
                "robot '{}': its name or joint names do not fit the robot topic ({} bytes)",
                robot.name,
                armpose_messages::ROBOT_NAMES_BYTES
            ))
        })?;
    robot_out.send(&robot_info)?;
    let t_setup = Instant::now();
    let estimator = PoseEstimator::new(&robot, params).map_err(|e| {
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
    let mut also_wake_on = vec![enc_in.listener()];
    if let (Some(d), Some(l)) = (&depth_in, &labels_in) {
        also_wake_on.push(d.listener());
        also_wake_on.push(l.listener());
    }
    let mut stage = KinematicsStage {
        robot_id: &robot_id,
        enc_in: &enc_in,
        depth_in: depth_in.as_ref(),
        labels_in: labels_in.as_ref(),
        output,
        robot_out,
        robot_info,
        estimator,
        dense,
        max_encoder_gap: args.max_encoder_gap,
        history: EncoderHistory::new(512, (args.max_encoder_gap * 1e9) as u64),
        // Buffers kept across frames, so that a frame does not allocate.
        depths: FrameRing::new(4),
        label_grids: FrameRing::new(4),
        encoders: vec![0.0; n_act],
        theta0: JointConfig(Vec::with_capacity(n_act)),
        estimate: PoseEstimator::empty_estimate(&robot),
        fk: Forward::for_robot(&robot),
        points: Vec::with_capacity(n_est),
        last_corrected: Vec::with_capacity(n_act),
        observations: vec![None; n_est],
        failed: SkipLog::default(),
        no_reading: SkipLog::default(),
        bad_encoders: SkipLog::default(),
        foreign_encoders: SkipLog::default(),
        bad_depth: BTreeMap::new(),
        missing: SkipLog::default(),
        robot,
    };
    Runner {
        ports: &ports,
        shutdown: &shutdown,
        robot_id: &robot_id,
        status_every: args.stage.status_every,
        also_wake_on,
    }
    .run(&joints, &mut stage)
}

/// The kinematics stage: a frame's corrected pose from its joint estimates, the encoder
/// readings around its capture time, and its depth and labels.
struct KinematicsStage<'a> {
    robot: armpose_robot::Robot,
    robot_id: &'a armpose_stage::frames::RobotId,
    enc_in: &'a Input<EncoderReading>,
    depth_in: Option<&'a SliceInput<u16, DepthHeader>>,
    labels_in: Option<&'a SliceInput<LabelPixel, LabelHeader>>,
    output: Output<Pose>,
    /// The robot topic, sent with every pose (4 KiB) so that a consumer has the names at once.
    robot_out: Output<RobotInfo>,
    robot_info: RobotInfo,
    estimator: PoseEstimator,
    dense: bool,
    max_encoder_gap: f64,
    history: EncoderHistory,
    depths: FrameRing<armpose_robot::Intrinsics, u16>,
    label_grids: FrameRing<GridSize, u8>,
    encoders: Vec<f64>,
    theta0: JointConfig,
    estimate: armpose_fit::Estimate,
    fk: Forward,
    points: Vec<[f64; 3]>,
    /// The last corrected angles (empty before the first correction).
    last_corrected: Vec<f64>,
    observations: Vec<Option<armpose_robot::JointObservation>>,
    /// Rate-limited logs, one per kind: a kind that keeps coming back is still seen, and a new
    /// kind is not drowned by an old one.
    failed: SkipLog,
    no_reading: SkipLog,
    bad_encoders: SkipLog,
    foreign_encoders: SkipLog,
    /// Per kind of problem with a depth frame.
    bad_depth: BTreeMap<&'static str, SkipLog>,
    missing: SkipLog,
}

impl Stage for KinematicsStage<'_> {
    const ID: StageId = StageId::Kinematics;
    const VERB: &'static str = "corrected";
    const INPUT: &'static str = "the joint estimates";
    type Input = Input<JointEstimates>;

    /// Keeps every encoder reading, and the depth frames and label grids the next joint
    /// estimates will be matched to.
    fn on_wake(&mut self) -> anyhow::Result<()> {
        let n_act = self.robot.actuated.len();
        let (robot_id, history, foreign, bad) = (
            self.robot_id,
            &mut self.history,
            &mut self.foreign_encoders,
            &mut self.bad_encoders,
        );
        let robot = &self.robot;
        self.enc_in.drain(|e| {
            if let Err(err) = robot_id.check("an encoder reading", e.robot_hash) {
                foreign.skip(err);
            } else if e.version != FORMAT_VERSION || e.n_joints as usize != n_act {
                bad.skip(format_args!(
                    "encoder reading {} (format {}, {} joints) does not fit robot '{}' ({n_act} actuated joints)",
                    e.seq, e.version, e.n_joints, robot.name
                ));
            } else if let Some(i) = e.angles[..n_act].iter().position(|v| !v.is_finite()) {
                // Not kept: a reading that is not a number would reach the pose.
                bad.skip(format_args!(
                    "encoder reading {}: joint '{}' is {}",
                    e.seq, robot.joints[robot.actuated[i]].name, e.angles[i]
                ));
            } else {
                history.push(e.time_ns, &e.angles[..n_act]);
            }
        })?;
        if let Some(d) = self.depth_in {
            let (bad, depths) = (&mut self.bad_depth, &mut self.depths);
            d.drain(|h, values| {
                if let Err(e) = robot_id.check("the depth frame", h.meta.robot_hash) {
                    let log = bad.entry("another robot").or_default();
                    log.skip(format_args!("frame {}: {e}", h.meta.seq));
                } else if h.meta.version != FORMAT_VERSION {
                    let log = bad.entry("message format").or_default();
                    log.skip(format_args!(
                        "frame {}: message format {} (expected {FORMAT_VERSION})",
                        h.meta.seq, h.meta.version
                    ));
                } else if let Err(e) = armpose_stage::checks::check_depth(h, values.len()) {
                    let log = bad.entry(e.kind()).or_default();
                    log.skip(format_args!(
                        "frame {}: {e}; no dense fit for it",
                        h.meta.seq
                    ));
                } else {
                    depths.keep(
                        h.meta.seq,
                        armpose_stage::frames::camera_of(h),
                        values.iter().copied(),
                    );
                }
            })?;
        }
        if let Some(l) = self.labels_in {
            let grids = &mut self.label_grids;
            l.drain(|h, values| {
                if h.meta.version == FORMAT_VERSION
                    && h.stride > 0
                    && (h.width as usize * h.height as usize) == values.len()
                {
                    grids.keep(
                        h.meta.seq,
                        GridSize {
                            width: h.width,
                            height: h.height,
                            stride: h.stride,
                        },
                        values.iter().map(|p| p.label),
                    );
                }
            })?;
        }
        Ok(())
    }

    fn process(
        &mut self,
        sample: &Sample<ipc::Service, JointEstimates, ()>,
        frame: &Frame,
    ) -> anyhow::Result<Outcome> {
        let est = *sample.payload();
        let robot = &self.robot;
        let (n_act, n_est) = (robot.actuated.len(), robot.parts.estimated.len());
        if est.n_joints as usize != n_est {
            return Ok(Outcome::skipped(
                "estimates size",
                format_args!(
                    "joint estimates of {} joints do not fit robot '{}' ({n_est})",
                    est.n_joints, robot.name
                ),
            ));
        }
        armpose_stage::frames::joint_observations(&est, &mut self.observations);
        let mut pose = Pose {
            meta: frame.meta,
            n_joints: n_act as u32,
            n_points: n_est as u32,
            ..Default::default()
        };
        let camera = camera_of(&est.meta);
        match self
            .history
            .at_into(est.meta.capture_time_ns, &mut self.theta0)
        {
            Some(time) => {
                pose.encoder_time_ns = time;
                pose.encoders[..n_act].copy_from_slice(&self.theta0.0);
                self.encoders.copy_from_slice(&self.theta0.0);
                let seq = est.meta.seq;
                let depth = self
                    .depths
                    .get(seq)
                    .map(|(camera, depth_mm)| DepthImage { camera, depth_mm });
                let labels = self.label_grids.get(seq).map(|(g, labels)| LabelGrid {
                    width: g.width,
                    height: g.height,
                    stride: g.stride,
                    labels,
                });
                if self.dense && (depth.is_none() || labels.is_none()) {
                    self.missing.skip(format_args!(
                        "frame {seq}: its {} had not arrived with its joint estimates: no dense fit for it",
                        if depth.is_none() { "depth" } else { "labels" }
                    ));
                }
                let input = FrameInput {
                    seq,
                    time_ns: est.meta.capture_time_ns,
                    encoders: &self.encoders,
                    estimates: &self.observations,
                    depth,
                    labels,
                    camera_pose: camera.as_ref(),
                };
                match self
                    .estimator
                    .estimate_into(robot, &input, &mut self.estimate)
                {
                    Ok(()) => {
                        let e = &self.estimate;
                        if let Some(why) = &e.dense_skipped {
                            let log = self.bad_depth.entry("dense fit").or_default();
                            log.skip(format_args!("frame {}: no dense fit: {why}", est.meta.seq));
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
                            pose.meta.camera_pose = armpose_robot::spatial::pose_to_array(c);
                        }
                        pose.bias[..n_act].copy_from_slice(&e.bias);
                        pose.bias_sigma[..n_act].copy_from_slice(&e.bias_sigma);
                        match armpose_robot::joint_positions_in_camera_into(
                            robot,
                            &e.config,
                            e.camera_pose.as_ref().or(camera.as_ref()),
                            &mut self.fk,
                            &mut self.points,
                        ) {
                            Ok(()) => {
                                for (o, p) in pose.points.iter_mut().zip(&self.points) {
                                    *o = [p[0] as f32, p[1] as f32, p[2] as f32];
                                }
                            }
                            Err(e) => {
                                tracing::warn!("frame {}: joint positions: {e}", est.meta.seq)
                            }
                        }
                        self.last_corrected.clear();
                        self.last_corrected.extend_from_slice(&e.config.0);
                    }
                    Err(e) => {
                        self.failed.degraded(format_args!(
                            "frame {}: correction failed: {e}; the encoders' pose published",
                            est.meta.seq
                        ));
                        pose.corrected[..n_act].copy_from_slice(&self.theta0.0);
                        pose.status = PoseStatus::Encoders as u32;
                    }
                }
            }
            None => {
                self.no_reading.degraded(format_args!(
                    "frame {}: no encoder reading within {} s of its capture time; the last corrected pose published",
                    est.meta.seq, self.max_encoder_gap
                ));
                if self.last_corrected.len() == n_act {
                    pose.corrected[..n_act].copy_from_slice(&self.last_corrected);
                }
                pose.status = PoseStatus::NoEncoders as u32;
            }
        }
        frame.stamp(&mut pose.meta);
        // The robot first, so that a consumer woken by the pose finds the names already there.
        self.robot_out.send(&self.robot_info)?;
        self.output.send(&pose)?;
        Ok(Outcome::Done)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn the_last_position_scale_given_wins_over_the_forests() {
        let a = Args::try_parse_from([
            "armpose-kinematics",
            "--position-sigma",
            "0.025",
            "--position-sigma",
            "0.04",
        ])
        .unwrap();
        assert_eq!(position_sigma(&a).unwrap(), 0.04);
        let a = Args::try_parse_from(["armpose-kinematics"]).unwrap();
        let shipped = armpose_models::default_forest_header().unwrap();
        assert_eq!(
            position_sigma(&a).unwrap(),
            shipped
                .position_sigma_m
                .unwrap_or(CorrectParams::default().position_sigma_m)
        );
        for bad in ["0", "-0.1", "nan", "inf", "5cm"] {
            let e =
                Args::try_parse_from(["armpose-kinematics", &format!("--position-sigma={bad}")])
                    .unwrap_err()
                    .to_string();
            assert!(e.contains("--position-sigma"), "{bad}: {e}");
        }
    }

    #[test]
    fn the_position_scale_comes_from_the_forest_named() {
        use armpose_forest::model::Node;
        use armpose_forest::{Forest, Tree, model_file};
        let dir = tempfile::tempdir().unwrap();
        let mut header = armpose_models::default_forest_header().unwrap();
        header.position_sigma_m = Some(0.025);
        let nc = header.classes.n_classes();
        let forest = Forest {
            header,
            trees: vec![Tree {
                nodes: vec![Node::leaf(0)],
                leaf_hist: vec![0; nc],
                vote_start: vec![0, 0],
                votes: Vec::new(),
            }],
        };
        let path = dir.path().join("scaled.forest");
        model_file::save(&forest, &path).unwrap();
        let p = path.to_str().unwrap();
        let a = Args::try_parse_from(["armpose-kinematics", "--forest", p]).unwrap();
        assert_eq!(position_sigma(&a).unwrap(), 0.025);
        let a = Args::try_parse_from([
            "armpose-kinematics",
            "--forest",
            p,
            "--position-sigma",
            "0.04",
        ])
        .unwrap();
        assert_eq!(position_sigma(&a).unwrap(), 0.04);
        // A forest that cannot be read is a configuration error naming it.
        let missing = dir.path().join("missing.forest");
        let a = Args::try_parse_from(["armpose-kinematics", "--forest", missing.to_str().unwrap()])
            .unwrap();
        let e = position_sigma(&a).unwrap_err();
        assert!(e.downcast_ref::<ConfigError>().is_some());
        assert!(format!("{e:#}").contains("missing.forest"), "{e:#}");
    }
}
