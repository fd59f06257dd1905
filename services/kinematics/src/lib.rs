//! `armpose-kinematics`: corrects the encoder pose of each frame so that it agrees with the joint
//! estimates (DESIGN.md step 6), and publishes the corrected angles, the encoder angles, the
//! corrected pose's joint positions in the camera frame, the residual and the iterations.
//! Encoder readings are matched to a frame by capture time (interpolated between the readings
//! around it), not by sequence number: a robot driver publishes them at its own rate.

mod encoders;

use std::time::{Duration, Instant};

use armpose_messages::{
    EncoderReading, FORMAT_VERSION, JointEstimates, Pose, PoseStatus, Stage, now_ns, topics,
};
use armpose_robot::{
    CorrectParams, CorrectStatus, Correction, Corrector, Forward, JointConfig, JointObservation,
};
use armpose_stage::{ConfigError, Ports, StageArgs};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use encoders::EncoderHistory;

/// Corrects the encoder pose with the joint estimates.
#[derive(clap::Parser, Debug)]
#[command(name = "armpose-kinematics", version)]
pub struct Args {
    #[command(flatten)]
    stage: StageArgs,
    /// Iterations of the correction at most.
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
}

/// Runs the stage until Ctrl-C, SIGTERM or (for a finite source) its end.
pub fn run(args: Args) -> anyhow::Result<()> {
    let armpose_stage::StageStart {
        shutdown,
        robot,
        robot_id,
    } = args.stage.start()?;
    let params = CorrectParams {
        max_iterations: args.max_iterations,
        prior_sigma_rad: args.encoder_sigma_deg.to_radians(),
        position_sigma_m: args.position_sigma,
        ..CorrectParams::default()
    };
    let mut corrector = Corrector::new(&robot, params).map_err(|e| {
        ConfigError::new(format!(
            "setting up the kinematics of '{}': {e}",
            robot.name
        ))
    })?;
    let ports = Ports::new("armpose-kinematics", &args.stage.namespace)?;
    let joints = ports.input::<JointEstimates>(topics::JOINTS, |m| m.meta.seq_key())?;
    let enc_in = ports.input::<EncoderReading>(topics::ENCODERS, |e| (e.seq, 0))?;
    let output = ports.output::<Pose>(topics::POSE)?;
    let n_act = robot.actuated.len();
    let n_est = robot.parts.estimated.len();
    let mut history = EncoderHistory::new(512, (args.max_encoder_gap * 1e9) as u64);
    // Buffers kept across frames, so that a frame does not allocate: the encoder pose, the
    // correction, the forward kinematics and the joint positions of the corrected pose.
    let mut theta0 = JointConfig(Vec::with_capacity(n_act));
    let mut correction = Correction {
        config: JointConfig(Vec::with_capacity(n_act)),
        ..Correction::default()
    };
    let mut fk = Forward::for_robot(&robot);
    let mut points: Vec<[f64; 3]> = Vec::with_capacity(n_est);
    // The last corrected angles (empty before the first correction).
    let mut last_corrected: Vec<f64> = Vec::with_capacity(n_act);
    let mut observations = vec![None; n_est];
    let mut status = armpose_stage::StageStatus::new("corrected", args.stage.status_every);
    let mut errors_logged = 0u32;
    let (mut foreign, mut foreign_encoders) = (
        armpose_stage::SkipLog::default(),
        armpose_stage::SkipLog::default(),
    );
    ports.run(&shutdown, &[joints.listener(), enc_in.listener()], Duration::from_millis(200), |_| {
        enc_in.drain(|e| {
            if let Err(err) = robot_id.check("an encoder reading", e.robot_hash) {
                foreign_encoders.skip(err);
            } else if e.version == FORMAT_VERSION && e.n_joints as usize == n_act {
                history.push(e.time_ns, &e.angles[..n_act]);
            }
        })?;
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
            for (o, e) in observations.iter_mut().zip(&est.joints) {
                *o = (e.valid != 0 && e.confidence > 0.0).then(|| JointObservation {
                    position: [e.position[0] as f64, e.position[1] as f64, e.position[2] as f64],
                    confidence: e.confidence as f64,
                });
            }
            let mut pose = Pose {
                meta: est.meta,
                n_joints: n_act as u32,
                n_points: n_est as u32,
                ..Default::default()
            };
            let camera = est.meta.camera_pose().map(|a| {
                Isometry3::from_parts(
                    Translation3::new(a[0], a[1], a[2]),
                    UnitQuaternion::from_quaternion(Quaternion::new(a[6], a[3], a[4], a[5])),
                )
            });
            match history.at_into(est.meta.capture_time_ns, &mut theta0) {
                Some(time) => {
                    pose.encoder_time_ns = time;
                    pose.encoders[..n_act].copy_from_slice(&theta0.0);
                    match corrector.correct_into(&robot, &theta0, &observations, camera.as_ref(), &mut correction) {
                        Ok(()) => {
                            let c = &correction;
                            pose.corrected[..n_act].copy_from_slice(&c.config.0);
                            pose.residual_m = c.residual_m as f32;
                            pose.iterations = c.iterations;
                            pose.used = c.used as u32;
                            pose.status = match c.status {
                                CorrectStatus::Converged => PoseStatus::Converged,
                                CorrectStatus::MaxIterations => PoseStatus::MaxIterations,
                                CorrectStatus::NotEnoughEstimates => PoseStatus::NotEnoughEstimates,
                            } as u32;
                            match armpose_robot::joint_positions_in_camera_into(
                                &robot, &c.config, camera.as_ref(), &mut fk, &mut points,
                            ) {
                                Ok(()) => {
                                    for (o, p) in pose.points.iter_mut().zip(&points) {
                                        *o = [p[0] as f32, p[1] as f32, p[2] as f32];
                                    }
                                }
                                Err(e) => tracing::warn!("frame {}: joint positions: {e}", est.meta.seq),
                            }
                            last_corrected.clear();
                            last_corrected.extend_from_slice(&c.config.0);
                        }
                        Err(e) => {
                            if errors_logged < 10 {
                                tracing::error!("frame {}: correction failed: {e}", est.meta.seq);
                                errors_logged += 1;
                            }
                            pose.corrected[..n_act].copy_from_slice(&theta0.0);
                            pose.status = PoseStatus::NotEnoughEstimates as u32;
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
