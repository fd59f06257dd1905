//! Camera poses for synthetic frames: the robot's own camera link on its joints, a fixed camera,
//! or cameras orbiting the robot.

use armpose_robot::spatial::look_at;
use armpose_robot::{Forward, JointConfig, JointId, LinkId, Robot};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::config::CameraSpec;
use crate::error::SynthError;
use crate::rng::{Stream, rng};

/// The default for a robot without a camera link: cameras all around it, looking at its middle.
pub fn default_orbit(robot: &Robot) -> CameraSpec {
    let fk = robot.forward(&JointConfig::mid_range(robot)).ok();
    let target = fk
        .map(|fk| {
            let n = fk.links.len().max(1) as f64;
            let c = fk
                .links
                .iter()
                .fold(Vector3::zeros(), |acc, p| acc + p.translation.vector)
                / n;
            [c.x, c.y, c.z]
        })
        .unwrap_or([0.0, 0.0, 0.5]);
    CameraSpec::Orbit {
        target,
        distance_m: [1.3, 2.2],
        azimuth_deg: [-180.0, 180.0],
        elevation_deg: [5.0, 45.0],
    }
}

/// Where the camera is in each frame.
#[derive(Debug, Clone)]
pub struct CameraRig {
    spec: CameraSpec,
    link: Option<LinkId>,
    /// The actuated joints that move the camera link, and their settings per camera pose.
    joints: Vec<JointId>,
    settings: Vec<Vec<f64>>,
    every: u64,
    jitter: f64,
    seed: u64,
}

impl CameraRig {
    /// Resolves the spec against the robot.
    pub fn new(
        robot: &Robot,
        spec: &CameraSpec,
        every: u64,
        jitter_deg: f64,
        seed: u64,
    ) -> Result<Self, SynthError> {
        let mut rig = CameraRig {
            spec: spec.clone(),
            link: None,
            joints: Vec::new(),
            settings: Vec::new(),
            every,
            jitter: jitter_deg.to_radians(),
            seed,
        };
        if let CameraSpec::Link { link } = spec {
            let l = robot.link(link).ok_or_else(|| {
                SynthError::Config(format!(
                    "camera link '{link}' is not a link of robot '{}'",
                    robot.name
                ))
            })?;
            rig.link = Some(l);
            rig.joints = robot.ancestors[l]
                .iter()
                .copied()
                .filter(|&j| robot.actuated_index[j].is_some())
                .collect();
            for pose in &robot.synth_hints.camera_poses {
                let mut values = Vec::new();
                for &j in &rig.joints {
                    let joint = &robot.joints[j];
                    let v = pose.get(&joint.name).map(|d| d.to_radians()).unwrap_or(0.0);
                    values.push(v.clamp(joint.limits.0, joint.limits.1));
                }
                rig.settings.push(values);
            }
            if rig.settings.is_empty() {
                rig.settings.push(
                    rig.joints
                        .iter()
                        .map(|&j| 0.0f64.clamp(robot.joints[j].limits.0, robot.joints[j].limits.1))
                        .collect(),
                );
            }
        }
        Ok(rig)
    }

    /// Joints that the camera rig sets (the motion must leave them alone).
    pub fn held_joints(&self) -> &[JointId] {
        &self.joints
    }

    /// Sets the camera joints for `frame`: the pose's setting plus jitter, inside the limits.
    pub fn set_joints(&self, robot: &Robot, frame: u64, q: &mut JointConfig) {
        if self.joints.is_empty() {
            return;
        }
        let setting = &self.settings[((frame / self.every) % self.settings.len() as u64) as usize];
        let mut r = rng(self.seed, Stream::CameraJitter, frame);
        for (&j, &v) in self.joints.iter().zip(setting) {
            let i = robot.actuated_index[j].expect("camera joints are actuated");
            let jit = if self.jitter > 0.0 {
                Normal::new(0.0, self.jitter)
                    .expect("finite")
                    .sample(&mut r)
            } else {
                0.0
            };
            q.0[i] = (v + jit).clamp(robot.joints[j].limits.0, robot.joints[j].limits.1);
        }
    }

    /// True when the camera rides on the robot (its pose follows from the joints).
    pub fn on_robot(&self) -> bool {
        self.link.is_some()
    }

    /// The optical frame's pose in the robot's base frame for `frame`.
    pub fn pose(&self, frame: u64, fk: &Forward) -> Isometry3<f64> {
        match &self.spec {
            CameraSpec::Link { .. } => fk.links[self.link.expect("resolved in new")],
            CameraSpec::LookAt { eye, target } => {
                look_at(Point3::from(*eye), Point3::from(*target), Vector3::z())
            }
            CameraSpec::Orbit {
                target,
                distance_m,
                azimuth_deg,
                elevation_deg,
            } => {
                let mut r = rng(self.seed, Stream::Camera, frame / self.every);
                let d = r.random_range(distance_m[0]..=distance_m[1]);
                let az = r.random_range(azimuth_deg[0]..=azimuth_deg[1]).to_radians();
                let el = r
                    .random_range(elevation_deg[0]..=elevation_deg[1])
                    .to_radians();
                let t = Point3::from(*target);
                let eye = t + Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * d;
                let pose = look_at(eye, t, Vector3::z());
                // Per-frame jitter of the view direction.
                let mut j = rng(self.seed, Stream::CameraJitter, frame);
                if self.jitter > 0.0 {
                    let n = Normal::new(0.0, self.jitter).expect("finite");
                    let rot = UnitQuaternion::from_euler_angles(
                        n.sample(&mut j),
                        n.sample(&mut j),
                        n.sample(&mut j),
                    );
                    Isometry3::from_parts(pose.translation, pose.rotation * rot)
                } else {
                    pose
                }
            }
        }
    }
}
