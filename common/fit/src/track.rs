//! The encoders' bias, learned over frames: a Kalman filter per joint whose measurement is each
//! accepted dense fit.
//!
//! Model: `encoder_k = true_k - bias_k + noise_k`, with a bias that stays constant but for a slow
//! random walk and, rarely, a jump (a joint re-homed). The filter predicts the bias (its variance
//! grows with the time since the last frame), gives the next fit its prior (centred on the
//! encoders plus the bias, as wide as the bias is uncertain plus the per-frame noise), then takes
//! the fit's angle less the encoder as a measurement of the bias, as precise as the image alone
//! makes it (the fit's data sigma). A measurement far outside its expected spread is not used; a
//! run of them means the bias jumped, and the joint starts over from its initial uncertainty.

use crate::dense::{DenseResult, DenseStatus};
use crate::error::FitError;

/// Settings of the bias filter.
#[derive(Debug, Clone, PartialEq)]
pub struct BiasParams {
    /// Standard deviation of the bias before any frame, radians (metres for prismatic joints).
    pub initial_sigma: f64,
    /// Random-walk rate of the bias, radians per square-root second.
    pub drift_per_sqrt_s: f64,
    /// Per-frame encoder noise, radians.
    pub frame_noise: f64,
    /// The fit's image-only sigma is multiplied by this before use (neighbouring pixels' errors
    /// are correlated, and the model is linearised).
    pub data_sigma_scale: f64,
    /// A measurement this many expected spreads from the estimate is an outlier.
    pub gate_sigmas: f64,
    /// This many outliers of one joint in a row restart it (the bias jumped).
    pub restart_after: u32,
    /// A gap longer than this (seconds) between frames makes the next one a fresh start for the
    /// pose (not for the bias).
    pub max_gap_s: f64,
}

impl Default for BiasParams {
    fn default() -> Self {
        BiasParams {
            initial_sigma: 4f64.to_radians(),
            drift_per_sqrt_s: 0.01f64.to_radians(),
            frame_noise: 0.15f64.to_radians(),
            data_sigma_scale: 3.0,
            gate_sigmas: 5.0,
            restart_after: 8,
            max_gap_s: 0.5,
        }
    }
}

/// The bias estimate of every actuated joint, carried from frame to frame.
#[derive(Debug, Clone)]
pub struct BiasTracker {
    params: BiasParams,
    bias: Vec<f64>,
    var: Vec<f64>,
    outliers: Vec<u32>,
    last: Option<(u64, u64)>,
    last_pose: Vec<f64>,
    restarts: u64,
    updates: u64,
}

impl BiasTracker {
    /// A tracker for `n` actuated joints, every bias 0 with the initial uncertainty.
    pub fn new(n: usize, params: BiasParams) -> Result<BiasTracker, FitError> {
        for (name, v) in [
            ("initial_sigma", params.initial_sigma),
            ("frame_noise", params.frame_noise),
            ("data_sigma_scale", params.data_sigma_scale),
            ("gate_sigmas", params.gate_sigmas),
            ("max_gap_s", params.max_gap_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(FitError::Params {
                    name,
                    message: format!("must be positive and finite, got {v}"),
                });
            }
        }
        if !(params.drift_per_sqrt_s.is_finite() && params.drift_per_sqrt_s >= 0.0) {
            return Err(FitError::Params {
                name: "drift_per_sqrt_s",
                message: format!(
                    "must be finite and not negative, got {}",
                    params.drift_per_sqrt_s
                ),
            });
        }
        let v0 = params.initial_sigma * params.initial_sigma;
        Ok(BiasTracker {
            bias: vec![0.0; n],
            var: vec![v0; n],
            outliers: vec![0; n],
            last: None,
            last_pose: Vec::with_capacity(n),
            restarts: 0,
            updates: 0,
            params,
        })
    }

    /// Forgets everything (a new sequence, or a robot re-calibrated).
    pub fn reset(&mut self) {
        let v0 = self.params.initial_sigma * self.params.initial_sigma;
        self.bias.fill(0.0);
        self.var.fill(v0);
        self.outliers.fill(0);
        self.last = None;
        self.last_pose.clear();
    }

    /// The current bias estimates (to add to the encoders).
    pub fn bias(&self) -> &[f64] {
        &self.bias
    }

    /// Their standard deviations.
    pub fn sigma(&self) -> impl Iterator<Item = f64> + '_ {
        self.var.iter().map(|v| v.sqrt())
    }

    /// Joints restarted after a run of outliers, so far.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Accepted fits used so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Predicts to the frame `(seq, time_ns)`: fills the fit's prior (centre and sigma per joint)
    /// from `encoders`, and returns the previous frame's pose when this frame follows it closely
    /// (the place to start the fit from), `None` otherwise.
    pub fn predict(
        &mut self,
        seq: u64,
        time_ns: u64,
        encoders: &[f64],
        centre: &mut [f64],
        sigma: &mut [f64],
    ) -> Option<&[f64]> {
        let dt = self
            .last
            .map_or(0.0, |(_, t)| time_ns.saturating_sub(t) as f64 * 1e-9);
        let q = self.params.drift_per_sqrt_s * self.params.drift_per_sqrt_s * dt;
        let noise2 = self.params.frame_noise * self.params.frame_noise;
        for k in 0..self.bias.len() {
            self.var[k] += q;
            centre[k] = encoders[k] + self.bias[k];
            sigma[k] = (self.var[k] + noise2).sqrt();
        }
        let follows = self
            .last
            .is_some_and(|(s, t)| seq == s + 1 && time_ns >= t && dt <= self.params.max_gap_s);
        self.last = Some((seq, time_ns));
        (follows && self.last_pose.len() == self.bias.len()).then_some(&self.last_pose[..])
    }

    /// Takes the frame's fit (after [`BiasTracker::predict`] for the same frame, with the same
    /// encoders and the prior it filled) as a measurement of the bias. A rejected fit changes
    /// nothing but the starting pose, which it clears.
    pub fn update(
        &mut self,
        encoders: &[f64],
        prior_centre: &[f64],
        prior_sigma: &[f64],
        fit: &DenseResult,
    ) {
        if fit.status != DenseStatus::Accepted {
            self.last_pose.clear();
            return;
        }
        self.updates += 1;
        let noise2 = self.params.frame_noise * self.params.frame_noise;
        for k in 0..self.bias.len() {
            let ds = fit.data_sigma[k] * self.params.data_sigma_scale;
            if !ds.is_finite() {
                self.outliers[k] = 0;
                continue;
            }
            // The image's own angle: the fit less its prior's pull (scalar posterior inverted).
            let sp2 = prior_sigma[k] * prior_sigma[k];
            let d2 = fit.data_sigma[k] * fit.data_sigma[k];
            let seen = fit.config.0[k] + (d2 / sp2).min(10.0) * (fit.config.0[k] - prior_centre[k]);
            let z = seen - encoders[k];
            let r = ds * ds + noise2;
            let innovation = z - self.bias[k];
            let spread = (self.var[k] + r).sqrt();
            if innovation.abs() > self.params.gate_sigmas * spread {
                self.outliers[k] += 1;
                if self.outliers[k] >= self.params.restart_after {
                    self.bias[k] = z;
                    self.var[k] = self.params.initial_sigma * self.params.initial_sigma;
                    self.outliers[k] = 0;
                    self.restarts += 1;
                }
                continue;
            }
            self.outliers[k] = 0;
            let gain = self.var[k] / (self.var[k] + r);
            self.bias[k] += gain * innovation;
            self.var[k] *= 1.0 - gain;
        }
        self.last_pose.clear();
        self.last_pose.extend_from_slice(&fit.config.0);
    }
}
