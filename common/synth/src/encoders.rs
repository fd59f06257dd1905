//! Simulated joint encoders: the truth plus a constant per-sequence bias (calibration error) and
//! small per-frame noise.

use armpose_robot::{JointConfig, Robot};
use rand_distr::{Distribution, Normal};

use crate::config::EncoderConfig;
use crate::rng::{Stream, rng};

/// The encoders of one sequence.
#[derive(Debug, Clone)]
pub struct Encoders {
    /// Constant bias per actuated joint: radians, or metres for prismatic joints (the angular draw
    /// times 0.01 m/rad, so 3 degrees read as about 0.5 mm).
    pub bias: Vec<f64>,
    noise_sigma: f64,
    seed: u64,
}

impl Encoders {
    /// Draws the sequence's bias for every actuated joint.
    pub fn new(robot: &Robot, cfg: &EncoderConfig, seed: u64) -> Self {
        let mut r = rng(seed, Stream::EncoderBias, 0);
        let sigma = cfg.bias_sigma_deg.to_radians();
        let bias = robot
            .actuated
            .iter()
            .map(|&j| {
                let b = if sigma > 0.0 {
                    Normal::new(0.0, sigma).expect("finite").sample(&mut r)
                } else {
                    0.0
                };
                if robot.joints[j].kind.is_rotational() {
                    b
                } else {
                    b * 0.01
                }
            })
            .collect();
        Encoders {
            bias,
            noise_sigma: cfg.noise_sigma_deg.to_radians(),
            seed,
        }
    }

    /// The readings of frame `frame` for the true configuration `truth`.
    pub fn read(&self, robot: &Robot, frame: u64, truth: &JointConfig) -> JointConfig {
        let mut r = rng(self.seed, Stream::EncoderNoise, frame);
        let mut q = truth.clone();
        for (i, &j) in robot.actuated.iter().enumerate() {
            let noise = if self.noise_sigma > 0.0 {
                Normal::new(0.0, self.noise_sigma)
                    .expect("finite")
                    .sample(&mut r)
            } else {
                0.0
            };
            let scale = if robot.joints[j].kind.is_rotational() {
                1.0
            } else {
                0.01
            };
            q.0[i] += self.bias[i] + noise * scale;
        }
        q
    }
}
