//! Smooth, non-periodic joint trajectories inside the limits, with per-frame perturbation.

use armpose_robot::{JointConfig, JointId, Robot};
use rand::Rng;
use rand_distr::{Distribution, Normal};

use crate::config::MotionConfig;
use crate::rng::{Stream, rng};

/// One joint's trajectory: the centre and half-width of its range and a sum of sines.
#[derive(Debug, Clone)]
struct JointMotion {
    centre: f64,
    half: f64,
    /// (amplitude, angular frequency, phase)
    sines: Vec<(f64, f64, f64)>,
}

/// Trajectories of the actuated joints that the motion drives (all but the camera's joints).
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// Per actuated joint; `None` for joints held elsewhere (camera joints).
    joints: Vec<Option<JointMotion>>,
    /// Per actuated joint: its limits, for clamping, and its range, for the perturbation.
    limits: Vec<(f64, f64)>,
    perturbation: f64,
    seed: u64,
}

impl Trajectory {
    /// Draws the trajectory of every actuated joint not in `held`, within the description's motion
    /// ranges where given, else the joint limits.
    pub fn new(robot: &Robot, cfg: &MotionConfig, seed: u64, held: &[JointId]) -> Self {
        let mut joints = Vec::new();
        let mut limits = Vec::new();
        for (i, &j) in robot.actuated.iter().enumerate() {
            let joint = &robot.joints[j];
            limits.push(joint.limits);
            if held.contains(&j) {
                joints.push(None);
                continue;
            }
            let (mut lo, mut hi) = joint.limits;
            if let Some([a, b]) = robot.synth_hints.motion_ranges_deg.get(&joint.name) {
                lo = a.to_radians().max(joint.limits.0);
                hi = b.to_radians().min(joint.limits.1);
            }
            let mut r = rng(seed, Stream::Trajectory, i as u64);
            let sines = (0..cfg.components)
                .map(|_| {
                    let amp = r.random_range(0.5..1.0);
                    let f = r.random_range(cfg.frequency_hz[0]..=cfg.frequency_hz[1]);
                    let phase = r.random_range(0.0..std::f64::consts::TAU);
                    (amp, std::f64::consts::TAU * f, phase)
                })
                .collect();
            joints.push(Some(JointMotion {
                centre: 0.5 * (lo + hi),
                half: 0.5 * (hi - lo),
                sines,
            }));
        }
        Trajectory {
            joints,
            limits,
            perturbation: cfg.perturbation,
            seed,
        }
    }

    /// The smooth configuration at time `t` (seconds); held joints are left at `base`'s values.
    pub fn smooth_at(&self, t: f64, base: &JointConfig) -> JointConfig {
        let mut q = base.clone();
        for (i, m) in self.joints.iter().enumerate() {
            if let Some(m) = m {
                let total: f64 = m.sines.iter().map(|s| s.0).sum();
                let s: f64 = m
                    .sines
                    .iter()
                    .map(|&(a, w, p)| a * (w * t + p).sin())
                    .sum::<f64>()
                    / total;
                q.0[i] = m.centre + m.half * s;
            }
        }
        q
    }

    /// The configuration of frame `frame` at time `t`: smooth motion plus a Gaussian perturbation
    /// proportional to each joint's range, clamped into the limits.
    pub fn at(&self, frame: u64, t: f64, base: &JointConfig) -> JointConfig {
        let mut q = self.smooth_at(t, base);
        let mut r = rng(self.seed, Stream::Perturbation, frame);
        for (i, m) in self.joints.iter().enumerate() {
            if m.is_some() && self.perturbation > 0.0 {
                let (lo, hi) = self.limits[i];
                let sigma = self.perturbation * (hi - lo);
                if sigma > 0.0 {
                    q.0[i] += Normal::new(0.0, sigma)
                        .expect("finite sigma")
                        .sample(&mut r);
                }
                q.0[i] = q.0[i].clamp(lo, hi);
            }
        }
        q
    }
}
