//! `armpose eval`'s scoring of the corrected pose: the kinematics stage's own estimator
//! (`armpose_fit::PoseEstimator`) run on each frame, its four stages' errors against the truth
//! beside the raw encoders' (encoders, votes: the joint-estimate correction, dense: the fit to the
//! depth pixels frame by frame, tracked: with the encoders' bias learned over the sequence).

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use armpose_fit::{
    DepthImage, Estimate, EstimatorParams, FrameInput, LabelGrid, Mode, PoseEstimator,
};
use armpose_forest::classify::Classification;
use armpose_metrics::PoseErrors;
use armpose_robot::{JointKind, JointObservation, Robot};

/// The methods, in the report's order.
pub const METHODS: [&str; 4] = ["encoders", "votes", "dense", "tracked"];
const ENCODERS: usize = 0;
const VOTES: usize = 1;
const DENSE: usize = 2;
const TRACKED: usize = 3;

/// Seconds of a sequence before the tracked estimate is scored.
pub const TRACKED_WARMUP_S: f64 = 3.0;

/// Scores the pose corrections of a dataset's frames.
pub struct PoseScoring {
    dense: PoseEstimator,
    tracked: Option<PoseEstimator>,
    errors: PoseErrors,
    dense_estimate: Estimate,
    tracked_estimate: Estimate,
    arm: Vec<usize>,
    arm_names: Vec<String>,
    arm_from: &'static str,
    /// Per frame: time (s) and each method's median arm-angle error (degrees).
    series: Vec<(f64, [Option<f64>; 4])>,
    t_dense: Vec<f64>,
    t_tracked: Vec<f64>,
    dense_runs: usize,
    dense_rejected: usize,
    /// Per dense-fit verdict (per-frame fits), how many frames.
    dense_verdicts: std::collections::BTreeMap<String, usize>,
    tracked_frames: usize,
    first_time_s: Option<f64>,
    /// Per frame, each method's pose: the lines of `poses.jsonl`.
    poses: Vec<serde_json::Value>,
    /// Per method, an external camera's pose errors against the truth: translation (mm) and
    /// rotation (degrees) per scored frame.
    camera_errors: [(Vec<f64>, Vec<f64>); 4],
}

/// Adds an external camera's pose errors against `truth` (translation in mm, rotation in degrees).
fn push_camera_error(
    errors: &mut (Vec<f64>, Vec<f64>),
    truth: &nalgebra::Isometry3<f64>,
    camera: Option<&nalgebra::Isometry3<f64>>,
) {
    if let Some(c) = camera {
        let e = truth.inverse() * c;
        errors.0.push(e.translation.vector.norm() * 1e3);
        errors.1.push(e.rotation.angle().to_degrees());
    }
}

/// The `arm` joints (indices into `Robot::actuated`): `names` when given, else the description's
/// `arm` role, else every estimated revolute joint.
pub fn arm_joints(
    robot: &Robot,
    names: Option<&[String]>,
) -> anyhow::Result<(Vec<usize>, &'static str)> {
    let actuated = |j: usize| robot.actuated_index[j];
    if let Some(names) = names {
        let ids = names
            .iter()
            .map(|n| {
                let j = robot.require_joint(n)?;
                actuated(j).with_context(|| format!("--arm-joints: joint '{n}' is not actuated"))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        return Ok((ids, "--arm-joints"));
    }
    if let Some(js) = robot.parts.roles.get("arm") {
        return Ok((
            js.iter().filter_map(|&j| actuated(j)).collect(),
            "the arm role",
        ));
    }
    let ids = robot
        .parts
        .estimated
        .iter()
        .filter(|&&j| {
            matches!(
                robot.joints[j].kind,
                JointKind::Revolute | JointKind::Continuous
            )
        })
        .filter_map(|&j| actuated(j))
        .collect();
    Ok((ids, "every estimated revolute joint"))
}

impl PoseScoring {
    /// Scoring with these settings; the tracked estimate only for a sequence.
    pub fn new(
        robot: &Robot,
        params: &EstimatorParams,
        sequence: bool,
        arm_names: Option<&[String]>,
    ) -> anyhow::Result<PoseScoring> {
        let with_mode = |mode| EstimatorParams {
            mode,
            ..params.clone()
        };
        let dense = PoseEstimator::new(robot, with_mode(Mode::Dense))
            .context("setting up the dense fit")?;
        let tracked = sequence
            .then(|| PoseEstimator::new(robot, with_mode(Mode::Tracked)))
            .transpose()
            .context("setting up the tracked fit")?;
        let names = |ids: &[usize]| ids.iter().map(|&j| robot.joints[j].name.clone()).collect();
        let (arm, arm_from) = arm_joints(robot, arm_names)?;
        let arm_names = arm
            .iter()
            .map(|&i| robot.joints[robot.actuated[i]].name.clone())
            .collect();
        Ok(PoseScoring {
            dense,
            tracked,
            errors: PoseErrors::with_methods(
                &METHODS,
                names(&robot.actuated),
                names(&robot.parts.estimated),
            ),
            dense_estimate: PoseEstimator::empty_estimate(robot),
            tracked_estimate: PoseEstimator::empty_estimate(robot),
            arm,
            arm_names,
            arm_from,
            series: Vec::new(),
            t_dense: Vec::new(),
            t_tracked: Vec::new(),
            dense_runs: 0,
            dense_rejected: 0,
            dense_verdicts: Default::default(),
            tracked_frames: 0,
            first_time_s: None,
            poses: Vec::new(),
            camera_errors: Default::default(),
        })
    }

    /// Runs the estimators on one frame and adds their errors. `None` when the frame lacks
    /// encoders or truth for the robot's joints.
    #[expect(
        clippy::too_many_arguments,
        reason = "one frame's record, truth, images and the stages' outputs"
    )]
    pub fn frame(
        &mut self,
        robot: &Robot,
        record: &armpose_dataset::FrameRecord,
        truth: &armpose_dataset::Truth,
        intrinsics: &armpose_dataset::Intrinsics,
        depth_mm: &[u16],
        classification: &Classification,
        estimates: &[Option<armpose_forest::JointEstimate>],
    ) -> anyhow::Result<Option<()>> {
        let (Some(encoders), Some(true_angles)) = (
            crate::eval::actuated_values(robot, &record.encoders),
            crate::eval::actuated_values(robot, &truth.joint_angles),
        ) else {
            return Ok(None);
        };
        let camera = record
            .camera_pose
            .map(|p| armpose_robot::spatial::pose_from_array(&p.to_array()));
        let obs: Vec<Option<JointObservation>> = estimates
            .iter()
            .map(|e| {
                e.map(|e| JointObservation {
                    position: e.position.map(|c| c as f64),
                    confidence: e.confidence as f64,
                })
            })
            .collect();
        let input = FrameInput {
            seq: record.seq,
            time_ns: (record.timestamp_s * 1e9).round() as u64,
            encoders: &encoders,
            estimates: &obs,
            depth: Some(DepthImage {
                camera: *intrinsics,
                depth_mm,
            }),
            labels: Some(LabelGrid {
                width: classification.width,
                height: classification.height,
                stride: classification.stride,
                labels: &classification.labels,
            }),
            camera_pose: camera.as_ref(),
        };
        let true_points = crate::eval::true_points(robot, truth);
        let t0 = Instant::now();
        self.dense
            .estimate_into(robot, &input, &mut self.dense_estimate)?;
        self.t_dense.push(t0.elapsed().as_secs_f64() * 1e3);
        let points = |q: &[f64], camera: Option<&nalgebra::Isometry3<f64>>| {
            armpose_robot::joint_positions_in_camera(
                robot,
                &armpose_robot::JointConfig(q.to_vec()),
                camera,
            )
        };
        let true_camera = armpose_robot::spatial::pose_from_array(&truth.camera_pose.to_array());
        let d = &self.dense_estimate;
        let dense_q = if d.dense_ran && d.dense.status == armpose_fit::DenseStatus::Accepted {
            d.dense.config.0.clone()
        } else {
            d.config.0.clone()
        };
        let dense_camera = d.camera_pose;
        if let Some(why) = &d.dense_skipped {
            *self
                .dense_verdicts
                .entry(format!("not run: {why}"))
                .or_default() += 1;
        }
        if d.dense_ran {
            self.dense_runs += 1;
            let verdict = match d.dense.implausible_joint {
                Some(i) => format!(
                    "{} ({})",
                    d.dense.status.as_str(),
                    robot
                        .actuated
                        .get(i)
                        .map_or("the camera's pose", |&j| robot.joints[j].name.as_str())
                ),
                None => d.dense.status.as_str().to_string(),
            };
            *self.dense_verdicts.entry(verdict).or_default() += 1;
            if d.dense.status != armpose_fit::DenseStatus::Accepted {
                self.dense_rejected += 1;
            }
        }
        let votes_q = if d.votes_accepted {
            d.votes.config.0.clone()
        } else {
            encoders.clone()
        };
        let mut row = [None; 4];
        for (m, q, c) in [
            (ENCODERS, &encoders, camera.as_ref()),
            (VOTES, &votes_q, camera.as_ref()),
            (DENSE, &dense_q, dense_camera.as_ref()),
        ] {
            self.errors
                .add_method(m, q, &true_angles, &points(q, c)?, &true_points);
            push_camera_error(&mut self.camera_errors[m], &true_camera, c);
            row[m] = self.arm_median_deg(q, &true_angles);
        }
        let mut line = serde_json::json!({
            "seq": record.seq,
            "timestamp_s": record.timestamp_s,
            "encoders": &encoders,
            "votes": &votes_q,
            "dense": &dense_q,
            "dense_source": d.source.as_str(),
        });
        let first = *self.first_time_s.get_or_insert(record.timestamp_s);
        if let Some(tracked) = self.tracked.as_mut() {
            let t0 = Instant::now();
            tracked.estimate_into(robot, &input, &mut self.tracked_estimate)?;
            self.t_tracked.push(t0.elapsed().as_secs_f64() * 1e3);
            let q = self.tracked_estimate.config.0.clone();
            line["tracked"] = serde_json::json!(&q);
            line["tracked_source"] = self.tracked_estimate.source.as_str().into();
            line["bias"] = serde_json::json!(&self.tracked_estimate.bias);
            row[TRACKED] = self.arm_median_deg(&q, &true_angles);
            let c = self.tracked_estimate.camera_pose;
            if let Some(c) = &c {
                line["tracked_camera_correction"] =
                    serde_json::json!(&self.tracked_estimate.camera_correction);
                line["tracked_camera"] =
                    serde_json::json!(armpose_robot::spatial::pose_to_array(c));
            }
            if record.timestamp_s - first >= TRACKED_WARMUP_S {
                self.errors.add_method(
                    TRACKED,
                    &q,
                    &true_angles,
                    &points(&q, c.as_ref())?,
                    &true_points,
                );
                push_camera_error(&mut self.camera_errors[TRACKED], &true_camera, c.as_ref());
                self.tracked_frames += 1;
            }
        }
        self.series.push((record.timestamp_s - first, row));
        self.poses.push(line);
        Ok(Some(()))
    }

    fn arm_median_deg(&self, q: &[f64], truth: &[f64]) -> Option<f64> {
        let mut e: Vec<f64> = self
            .arm
            .iter()
            .map(|&i| {
                armpose_metrics::pose_error::angle_diff(q[i], truth[i])
                    .abs()
                    .to_degrees()
            })
            .collect();
        armpose_metrics::stats::median(&mut e)
    }

    /// The report's `pose_correction` section.
    pub fn report(&self, robot: &Robot) -> serde_json::Value {
        let methods: Vec<usize> = if self.tracked.is_some() {
            vec![ENCODERS, VOTES, DENSE, TRACKED]
        } else {
            vec![ENCODERS, VOTES, DENSE]
        };
        let names = |ids: &[usize]| -> Vec<String> {
            ids.iter().map(|&j| robot.joints[j].name.clone()).collect()
        };
        let arm_names = &self.arm_names;
        let arm_refs: Vec<&str> = arm_names.iter().map(String::as_str).collect();
        let by_method = |f: &dyn Fn(usize) -> Option<f64>| -> serde_json::Value {
            methods
                .iter()
                .map(|&m| (METHODS[m].to_string(), f(m).into()))
                .collect::<serde_json::Map<_, _>>()
                .into()
        };
        let mut out = serde_json::Map::new();
        out.insert("frames".into(), self.errors.frames().into());
        out.insert(
            "arm_joints".into(),
            serde_json::json!({"joints": arm_names, "from": self.arm_from}),
        );
        out.insert(
            "arm_angles_deg".into(),
            by_method(&|m| {
                self.errors
                    .pooled_angles_of(m, &arm_refs)
                    .map(f64::to_degrees)
            }),
        );
        let mut pooled = |key: String, ids: Vec<String>| {
            let refs: Vec<&str> = ids.iter().map(String::as_str).collect();
            out.insert(key, by_method(&|m| self.errors.pooled_points_of(m, &refs)));
        };
        for (role, ids) in &robot.parts.roles {
            pooled(format!("{role}_position_m"), names(ids));
        }
        pooled("all_position_m".into(), names(&robot.parts.estimated));
        let angle_rows: Vec<serde_json::Value> = self
            .errors
            .angle_table()
            .into_iter()
            .map(|(name, medians, frames)| {
                let mut row = serde_json::Map::new();
                row.insert("joint".into(), name.into());
                for &m in &methods {
                    row.insert(
                        format!("{}_deg", METHODS[m]),
                        medians[m].map(f64::to_degrees).into(),
                    );
                }
                row.insert("frames".into(), frames.into());
                row.into()
            })
            .collect();
        out.insert("angles".into(), angle_rows.into());
        let point_rows: Vec<serde_json::Value> = self
            .errors
            .point_table()
            .into_iter()
            .map(|(name, medians, frames)| {
                let mut row = serde_json::Map::new();
                row.insert("joint".into(), name.into());
                for &m in &methods {
                    row.insert(format!("{}_m", METHODS[m]), medians[m].into());
                }
                row.insert("frames".into(), frames.into());
                row.into()
            })
            .collect();
        out.insert("positions".into(), point_rows.into());
        if robot.camera_link.is_none() {
            let median = |v: &[f64]| armpose_metrics::stats::median(&mut v.to_vec());
            out.insert(
                "camera_pose_error".into(),
                serde_json::json!({
                    "translation_mm": by_method(&|m| median(&self.camera_errors[m].0)),
                    "rotation_deg": by_method(&|m| median(&self.camera_errors[m].1)),
                }),
            );
        }
        out.insert(
            "dense_rejected_fraction".into(),
            (self.dense_rejected as f64 / self.dense_runs.max(1) as f64).into(),
        );
        let stats = |v: &[f64]| {
            let mut s = v.to_vec();
            let mut at = |q: f64| armpose_metrics::stats::quantile(&mut s, q);
            serde_json::json!({"median": at(0.5), "p99": at(0.99), "max": at(1.0)})
        };
        out.insert(
            "dense_verdicts".into(),
            serde_json::to_value(&self.dense_verdicts).unwrap_or_default(),
        );
        out.insert("dense_ms".into(), stats(&self.t_dense));
        if let Some(t) = &self.tracked {
            out.insert("tracked_ms".into(), stats(&self.t_tracked));
            out.insert("tracked_updates".into(), t.tracker().updates().into());
            out.insert("tracked_restarts".into(), t.tracker().restarts().into());
            out.insert("tracked_warmup_s".into(), TRACKED_WARMUP_S.into());
            out.insert("tracked_frames".into(), self.tracked_frames.into());
        }
        out.into()
    }

    /// Writes each frame's pose per method (actuated joint order, radians), one JSON object a
    /// line.
    pub fn write_poses(&self, path: &Path) -> anyhow::Result<()> {
        let mut text = String::new();
        for l in &self.poses {
            text.push_str(&l.to_string());
            text.push('\n');
        }
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
    }

    /// Writes the per-frame median arm-angle error of each method against time.
    pub fn plot(&self, path: &Path) -> anyhow::Result<()> {
        let n = if self.tracked.is_some() { 4 } else { 3 };
        let series: Vec<(String, Vec<(f64, f64)>)> = (0..n)
            .map(|m| {
                (
                    METHODS[m].to_string(),
                    self.series
                        .iter()
                        .filter_map(|(t, row)| row[m].map(|v| (*t, v)))
                        .collect(),
                )
            })
            .collect();
        armpose_metrics::plots::line_chart(
            path,
            "Median arm joint-angle error per frame",
            "time (s)",
            "error (deg)",
            &series,
        )?;
        Ok(())
    }

    /// One line for the terminal: the four methods' median arm-angle errors.
    pub fn summary(&self) -> String {
        let refs: Vec<&str> = self.arm_names.iter().map(String::as_str).collect();
        let n = if self.tracked.is_some() { 4 } else { 3 };
        let cells: Vec<String> = (0..n)
            .map(|m| {
                let v = self.errors.pooled_angles_of(m, &refs);
                format!(
                    "{} {}",
                    METHODS[m],
                    v.map_or("n/a".into(), |v| format!("{:.2}", v.to_degrees()))
                )
            })
            .collect();
        format!(
            "median arm joint-angle error (deg, {}): {}",
            self.arm_from,
            cells.join(", ")
        )
    }
}
