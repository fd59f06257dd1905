//! The encoders' bias, learned over frames: a Kalman filter over all joints together whose
//! update is each accepted dense fit.
//!
//! Model: `true = encoder + bias + noise`, with a bias that stays constant but for a slow random
//! walk and, rarely, a jump (a joint re-homed). The filter predicts the bias (its covariance grows
//! with the time since the last frame) and gives the next fit its prior: centred on the encoders
//! plus the bias, with the bias's covariance plus the per-frame noise as its full information
//! matrix (the joints' errors are correlated: two roll joints that the image sees only together
//! stay coupled). The fit minimises that prior together with the image's terms, which is the
//! Kalman update itself: its result less the encoders is the new bias, and its curvature the new
//! information. A joint that the fit moves far outside the prior's spread, frame after frame, had
//! its bias jump: it starts over from its initial uncertainty.
//!
//! An external camera's recorded pose has a constant error of the same kind (a calibration's):
//! its 6 corrections (`crate::dense::CAMERA_PARAMETERS`) join the state after the joints, as
//! "joints" whose reading is always 0, and are learned the same way.

use nalgebra::{DMatrix, DVector};

use crate::dense::{CAMERA_PARAMETERS, DenseResult, DenseStatus};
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
    /// The image's information is divided by the square of this before use (neighbouring
    /// pixels' errors are correlated, and the model is linearised): the filter trusts a frame
    /// less than the fit does.
    pub data_sigma_scale: f64,
    /// A fit this many prior spreads from the prior's centre is an outlier for that joint.
    pub gate_sigmas: f64,
    /// This many outliers of one joint in a row restart it (the bias jumped).
    pub restart_after: u32,
    /// A gap longer than this (seconds) between frames makes the next one a fresh start for the
    /// pose (not for the bias).
    pub max_gap_s: f64,
    /// A frame's fit starts from the last accepted pose when that is the previous frame's (within
    /// `max_gap_s`) or at most this old (seconds): at a camera's rate, one rejected fit does not
    /// cost the next frame a fresh start, while a slow sequence's older pose is too far off.
    pub follow_within_s: f64,
    /// An external camera's recorded pose: standard deviation of its error before any frame
    /// (the calibration's), translation in metres and rotation in radians.
    pub camera_initial_sigma_m: f64,
    pub camera_initial_sigma_rad: f64,
    /// Per-frame noise of the camera's pose (a fixed camera's mount, the model's linearisation).
    pub camera_frame_noise_m: f64,
    pub camera_frame_noise_rad: f64,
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
            follow_within_s: 0.15,
            camera_initial_sigma_m: 0.01,
            camera_initial_sigma_rad: 1f64.to_radians(),
            camera_frame_noise_m: 0.0005,
            camera_frame_noise_rad: 0.02f64.to_radians(),
        }
    }
}

/// The bias estimate of every actuated joint, carried from frame to frame.
#[derive(Debug, Clone)]
pub struct BiasTracker {
    params: BiasParams,
    /// Per state entry (the joints, then the camera's corrections): the initial variance, the
    /// random walk's variance per second and the per-frame noise's variance.
    initial_var: Vec<f64>,
    drift_var: Vec<f64>,
    noise_var: Vec<f64>,
    bias: Vec<f64>,
    /// The bias's covariance.
    cov: DMatrix<f64>,
    /// The last prior's covariance and information (bias covariance plus the per-frame noise).
    prior_cov: DMatrix<f64>,
    prior_info: DMatrix<f64>,
    work: DMatrix<f64>,
    /// Scratch of the update: the tempered information, a factorisation's room, the right-hand
    /// side and the step (so that a frame does not allocate).
    tempered: DMatrix<f64>,
    scratch: DMatrix<f64>,
    rhs: DVector<f64>,
    step: DVector<f64>,
    unit: DVector<f64>,
    outliers: Vec<u32>,
    last: Option<(u64, u64)>,
    last_pose: Vec<f64>,
    /// The frame (sequence number, time) whose accepted fit `last_pose` is.
    pose_at: Option<(u64, u64)>,
    restarts: u64,
    updates: u64,
}

impl BiasTracker {
    /// A tracker for `joints` actuated joints and, with `camera`, an external camera's pose:
    /// every bias 0 with the initial uncertainty.
    pub fn new(joints: usize, camera: bool, params: BiasParams) -> Result<BiasTracker, FitError> {
        for (name, v) in [
            ("camera_initial_sigma_m", params.camera_initial_sigma_m),
            ("camera_initial_sigma_rad", params.camera_initial_sigma_rad),
            ("camera_frame_noise_m", params.camera_frame_noise_m),
            ("camera_frame_noise_rad", params.camera_frame_noise_rad),
            ("initial_sigma", params.initial_sigma),
            ("frame_noise", params.frame_noise),
            ("data_sigma_scale", params.data_sigma_scale),
            ("gate_sigmas", params.gate_sigmas),
            ("max_gap_s", params.max_gap_s),
            ("follow_within_s", params.follow_within_s),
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
        let sq = |v: f64| v * v;
        let cam = if camera { CAMERA_PARAMETERS } else { 0 };
        let n = joints + cam;
        let per = |joint: f64, metres: f64, radians: f64| -> Vec<f64> {
            (0..n)
                .map(|k| match k {
                    k if k < joints => joint,
                    k if k < joints + 3 => metres,
                    _ => radians,
                })
                .collect()
        };
        let initial_var = per(
            sq(params.initial_sigma),
            sq(params.camera_initial_sigma_m),
            sq(params.camera_initial_sigma_rad),
        );
        // A fixed camera does not wander: its error is constant but for a rare jump (a bump).
        let drift_var = per(sq(params.drift_per_sqrt_s), 0.0, 0.0);
        let noise_var = per(
            sq(params.frame_noise),
            sq(params.camera_frame_noise_m),
            sq(params.camera_frame_noise_rad),
        );
        Ok(BiasTracker {
            bias: vec![0.0; n],
            cov: DMatrix::from_diagonal(&DVector::from_vec(initial_var.clone())),
            initial_var,
            drift_var,
            noise_var,
            prior_cov: DMatrix::zeros(n, n),
            prior_info: DMatrix::zeros(n, n),
            work: DMatrix::zeros(n, n),
            tempered: DMatrix::zeros(n, n),
            scratch: DMatrix::zeros(n, n),
            rhs: DVector::zeros(n),
            step: DVector::zeros(n),
            unit: DVector::zeros(n),
            outliers: vec![0; n],
            last: None,
            last_pose: Vec::with_capacity(n),
            pose_at: None,
            restarts: 0,
            updates: 0,
            params,
        })
    }

    /// Forgets everything (a new sequence, or a robot re-calibrated).
    pub fn reset(&mut self) {
        self.bias.fill(0.0);
        self.cov.fill(0.0);
        for (k, &v) in self.initial_var.iter().enumerate() {
            self.cov[(k, k)] = v;
        }
        self.outliers.fill(0);
        self.last = None;
        self.last_pose.clear();
        self.pose_at = None;
    }

    /// The current bias estimates (to add to the encoders), then the camera's corrections.
    pub fn bias(&self) -> &[f64] {
        &self.bias
    }

    /// Their standard deviations.
    pub fn sigma(&self) -> impl Iterator<Item = f64> + '_ {
        (0..self.bias.len()).map(|k| self.cov[(k, k)].max(0.0).sqrt())
    }

    /// Joints restarted after a run of outliers, so far.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Accepted fits used so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The information matrix of the last prior ([`BiasTracker::predict`]), for the fit.
    pub fn prior_information(&self) -> &DMatrix<f64> {
        &self.prior_info
    }

    /// Predicts to the frame `(seq, time_ns)`: fills the fit's prior (centre and sigma per state
    /// entry; its full information in [`BiasTracker::prior_information`]) from `encoders` (the
    /// actuated joints; the camera's readings are 0), and returns the last accepted pose when
    /// this frame follows it closely (the place to start the fit from), `None` otherwise.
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
        for (k, c) in centre.iter_mut().enumerate().take(self.bias.len()) {
            self.cov[(k, k)] += self.drift_var[k] * dt;
            *c = encoders.get(k).copied().unwrap_or(0.0) + self.bias[k];
        }
        self.prior_cov.copy_from(&self.cov);
        for (k, s) in sigma.iter_mut().enumerate().take(self.bias.len()) {
            self.prior_cov[(k, k)] += self.noise_var[k];
            *s = self.prior_cov[(k, k)].sqrt();
        }
        invert_spd(
            &self.prior_cov,
            &mut self.work,
            &mut self.unit,
            &mut self.prior_info,
        );
        let follows = self.pose_at.is_some_and(|(s, t)| {
            let age = time_ns.saturating_sub(t) as f64 * 1e-9;
            seq > s
                && time_ns >= t
                && ((seq == s + 1 && age <= self.params.max_gap_s)
                    || age <= self.params.follow_within_s)
        });
        self.last = Some((seq, time_ns));
        (follows && self.last_pose.len() == encoders.len()).then_some(&self.last_pose[..])
    }

    /// Takes the frame's fit (made with the prior of [`BiasTracker::predict`] for the same frame
    /// and the same encoders) as the update. A rejected fit changes nothing: the next frame starts
    /// from the last accepted pose.
    pub fn update(
        &mut self,
        encoders: &[f64],
        prior_centre: &[f64],
        prior_sigma: &[f64],
        fit: &DenseResult,
    ) {
        let n = self.bias.len();
        if fit.status != DenseStatus::Accepted || fit.information.nrows() != n {
            return;
        }
        let joints = fit.config.0.len();
        let value = |k: usize| {
            if k < joints {
                fit.config.0[k]
            } else {
                fit.camera[k - joints]
            }
        };
        let reading = |k: usize| encoders.get(k).copied().unwrap_or(0.0);
        let adjusted = |i: usize| fit.information[(i, i)] != 0.0;
        // A joint the image puts far outside the prior, frame after frame, was re-homed; a frame
        // that does so for any joint teaches nothing else (a fit in a wrong basin would).
        let mut gated = false;
        for k in 0..n {
            let moved = value(k) - prior_centre[k];
            if !adjusted(k) || moved.abs() <= self.params.gate_sigmas * prior_sigma[k] {
                self.outliers[k] = 0;
                continue;
            }
            gated = true;
            self.outliers[k] += 1;
            if self.outliers[k] >= self.params.restart_after {
                self.bias[k] = value(k) - reading(k);
                for j in 0..n {
                    self.cov[(k, j)] = 0.0;
                    self.cov[(j, k)] = 0.0;
                }
                self.cov[(k, k)] = self.initial_var[k];
                self.outliers[k] = 0;
                self.restarts += 1;
            }
        }
        if gated {
            return;
        }
        self.updates += 1;
        // The fit's posterior information (prior + image), where it adjusted both joints.
        let post = |i: usize, k: usize| {
            if adjusted(i) && adjusted(k) {
                fit.information[(i, k)]
            } else {
                self.prior_info[(i, k)]
            }
        };
        // The image's information tempered: prior + (posterior - prior) / s^2. The fit's step
        // from the prior's centre, d, satisfies (prior + image) d = image (theta_image - centre),
        // so the tempered step is tempered^-1 (posterior d) / s^2.
        let t = 1.0 / (self.params.data_sigma_scale * self.params.data_sigma_scale);
        for i in 0..n {
            for k in 0..n {
                let p = self.prior_info[(i, k)];
                self.work[(i, k)] = p + t * (post(i, k) - p);
            }
        }
        for i in 0..n {
            let r: f64 = prior_centre
                .iter()
                .enumerate()
                .map(|(k, c)| post(i, k) * (value(k) - c))
                .sum();
            self.rhs[i] = r * t;
        }
        self.tempered.copy_from(&self.work);
        invert_spd(
            &self.tempered,
            &mut self.scratch,
            &mut self.unit,
            &mut self.cov,
        );
        self.step.gemv(1.0, &self.cov, &self.rhs, 0.0);
        for (k, b) in self.bias.iter_mut().enumerate() {
            *b = prior_centre[k] + self.step[k] - reading(k);
        }
        self.last_pose.clear();
        self.last_pose.extend_from_slice(&fit.config.0);
        self.pose_at = self.last;
    }
}

/// `out = a^-1` for a symmetric positive definite `a` (`work` and `unit` as scratch, all sized
/// alike); a matrix that is not positive definite leaves `out` as its diagonal's inverse.
fn invert_spd(
    a: &DMatrix<f64>,
    work: &mut DMatrix<f64>,
    unit: &mut DVector<f64>,
    out: &mut DMatrix<f64>,
) {
    let n = a.nrows();
    work.copy_from(a);
    let m = std::mem::replace(work, DMatrix::zeros(0, 0));
    match nalgebra::Cholesky::new(m) {
        Some(chol) => {
            for c in 0..n {
                unit.fill(0.0);
                unit[c] = 1.0;
                chol.solve_mut(unit);
                out.set_column(c, unit);
            }
            *work = chol.unpack_dirty();
        }
        None => {
            out.fill(0.0);
            for k in 0..n {
                out[(k, k)] = 1.0 / a[(k, k)].max(f64::MIN_POSITIVE);
            }
            *work = DMatrix::zeros(n, n);
        }
    }
}
