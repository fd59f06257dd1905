//! One frame's corrected pose, the way the kinematics stage makes it (and `armpose eval` scores
//! it): the joint-estimate correction from the encoders (the paper's step 6), then the dense fit
//! to the depth pixels from there, then, over frames, the encoders' bias.
//!
//! Every step that fails its own plausibility check falls back to the one before it, and the
//! result says which one it is ([`Source`]): a wild pose is never passed on as the image's.

use armpose_robot::{
    CorrectParams, CorrectStatus, Correction, Corrector, JointConfig, JointObservation, Robot,
};
use nalgebra::Isometry3;

use crate::dense::{
    CAMERA_PARAMETERS, DenseFit, DenseParams, DenseResult, DenseStatus, DepthImage, LabelGrid,
    corrected_camera,
};
use crate::error::FitError;
use crate::track::{BiasParams, BiasTracker};

/// How far the estimator goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// The joint-estimate correction only (the paper's).
    Votes,
    /// Then the dense fit, frame by frame, without memory.
    Dense,
    /// Then the dense fit with the encoders' bias learned over frames (the default).
    #[default]
    Tracked,
}

impl Mode {
    /// The mode's name in reports and options.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Votes => "votes",
            Mode::Dense => "dense",
            Mode::Tracked => "tracked",
        }
    }
}

/// Where a frame's pose comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The dense fit: the depth pixels explain it.
    Dense,
    /// The joint-estimate correction (the dense fit was rejected, not run or not asked for).
    Votes,
    /// The encoders (plus the learned bias in tracked mode): every correction was rejected.
    Encoders,
}

impl Source {
    /// The source's name, as reports write it.
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Dense => "dense",
            Source::Votes => "votes",
            Source::Encoders => "encoders",
        }
    }
}

/// Settings of the estimator.
#[derive(Debug, Clone)]
pub struct EstimatorParams {
    pub mode: Mode,
    /// The joint-estimate correction.
    pub votes: CorrectParams,
    /// A joint-estimate correction whose RMS residual ends above this (metres) is rejected.
    pub max_votes_residual_m: f64,
    /// The dense fit.
    pub dense: DenseParams,
    /// Cost evaluations of a dense fit that starts from the previous frame's pose (tracked mode,
    /// consecutive frames): that start is close, and the budget bounds the stage's time.
    pub tracking_evaluations: u32,
    /// Cost evaluations of a tracked fit that cannot start from a recent pose (it starts from
    /// the votes' result, centred on the encoders plus the learned bias, which is close after the
    /// first seconds): fewer than a per-frame fit's, which bounds the stage's worst frame.
    pub fresh_evaluations: u32,
    /// The bias filter (tracked mode).
    pub bias: BiasParams,
}

impl Default for EstimatorParams {
    fn default() -> Self {
        EstimatorParams {
            mode: Mode::default(),
            votes: CorrectParams::default(),
            max_votes_residual_m: 0.15,
            dense: DenseParams::default(),
            tracking_evaluations: 12,
            fresh_evaluations: 24,
            bias: BiasParams::default(),
        }
    }
}

/// What one frame gives the estimator.
#[derive(Debug, Clone, Copy)]
pub struct FrameInput<'a> {
    pub seq: u64,
    pub time_ns: u64,
    /// The encoder reading matched to the frame (actuated order).
    pub encoders: &'a [f64],
    /// The vote stage's joint estimates (`robot.parts.estimated` order, camera frame).
    pub estimates: &'a [Option<JointObservation>],
    /// The depth frame and the labels; without them the dense fit is not run.
    pub depth: Option<DepthImage<'a>>,
    pub labels: Option<LabelGrid<'a>>,
    /// The camera in the robot's base frame, as recorded, when the robot carries none.
    pub camera_pose: Option<&'a Isometry3<f64>>,
}

/// One frame's result.
#[derive(Debug, Clone)]
pub struct Estimate {
    /// The pose passed on (actuated order).
    pub config: JointConfig,
    pub source: Source,
    /// The joint-estimate correction, from the encoders (plus the bias in tracked mode).
    pub votes: Correction,
    /// Whether the joint-estimate correction passed its check.
    pub votes_accepted: bool,
    /// Whether the dense fit ran on this frame.
    pub dense_ran: bool,
    /// Why the frame's depth or labels could not be fitted, when they could not.
    pub dense_skipped: Option<String>,
    /// The dense fit (meaningful when it ran).
    pub dense: DenseResult,
    /// The prior's centre: the encoders, plus the bias in tracked mode (then, for an external
    /// camera, its corrections: [`crate::dense::Prior`]).
    pub prior_centre: Vec<f64>,
    /// The bias estimates and their standard deviations (actuated order; zeros and the initial
    /// sigma outside tracked mode).
    pub bias: Vec<f64>,
    pub bias_sigma: Vec<f64>,
    /// The external camera's pose that goes with `config` (the dense fit's, or the recorded one
    /// with the learned correction); `None` when the robot carries its camera.
    pub camera_pose: Option<Isometry3<f64>>,
    /// The learned correction of the external camera's recorded pose and its standard deviations
    /// ([`CAMERA_PARAMETERS`] values each; empty when the robot carries its camera).
    pub camera_correction: Vec<f64>,
    pub camera_sigma: Vec<f64>,
}

/// The corrected pose of each frame, from the encoders, the joint estimates and the depth.
pub struct PoseEstimator {
    params: EstimatorParams,
    corrector: Corrector,
    dense: Option<DenseFit>,
    tracker: BiasTracker,
    prior_sigma: Vec<f64>,
    /// Whether the robot's camera is external (its pose is fitted and learned too).
    external: bool,
    start: JointConfig,
    theta0: JointConfig,
}

impl PoseEstimator {
    /// An estimator for `robot` (the dense fit's grids are built here when the mode needs them).
    pub fn new(robot: &Robot, params: EstimatorParams) -> Result<PoseEstimator, FitError> {
        if !(params.max_votes_residual_m.is_finite() && params.max_votes_residual_m > 0.0) {
            return Err(FitError::Params {
                name: "max_votes_residual_m",
                message: format!(
                    "must be positive and finite, got {}",
                    params.max_votes_residual_m
                ),
            });
        }
        let corrector = Corrector::new(robot, params.votes.clone())?;
        let dense = match params.mode {
            Mode::Votes => None,
            Mode::Dense | Mode::Tracked => Some(DenseFit::new(robot, params.dense)?),
        };
        let n = robot.actuated.len();
        let external = robot.camera_link.is_none();
        let tracker = BiasTracker::new(n, external, params.bias.clone())?;
        Ok(PoseEstimator {
            prior_sigma: vec![params.votes.prior_sigma_rad; n],
            external,
            params,
            corrector,
            dense,
            tracker,
            start: JointConfig(vec![0.0; n]),
            theta0: JointConfig(vec![0.0; n]),
        })
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.params.mode
    }

    /// The bias filter's state.
    pub fn tracker(&self) -> &BiasTracker {
        &self.tracker
    }

    /// Forgets what was learned across frames.
    pub fn reset(&mut self) {
        self.tracker.reset();
    }

    /// A fresh result for `robot`, to be filled by [`PoseEstimator::estimate_into`].
    pub fn empty_estimate(robot: &Robot) -> Estimate {
        let n = robot.actuated.len();
        Estimate {
            config: JointConfig(Vec::with_capacity(n)),
            source: Source::Encoders,
            votes: Correction {
                config: JointConfig(Vec::with_capacity(n)),
                ..Correction::default()
            },
            votes_accepted: false,
            dense_ran: false,
            dense_skipped: None,
            dense: DenseResult::default(),
            prior_centre: Vec::with_capacity(n + CAMERA_PARAMETERS),
            bias: Vec::with_capacity(n),
            bias_sigma: Vec::with_capacity(n),
            camera_pose: None,
            camera_correction: Vec::with_capacity(CAMERA_PARAMETERS),
            camera_sigma: Vec::with_capacity(CAMERA_PARAMETERS),
        }
    }

    /// Estimates one frame's pose into `out`. Errors (bad lengths, non-finite encoders, another
    /// robot) leave `out` unchanged, and in tracked mode the state too.
    pub fn estimate_into(
        &mut self,
        robot: &Robot,
        input: &FrameInput<'_>,
        out: &mut Estimate,
    ) -> Result<(), FitError> {
        let n = robot.actuated.len();
        if input.encoders.len() != n {
            return Err(FitError::Input(format!(
                "{} encoder values for {} actuated joints",
                input.encoders.len(),
                n
            )));
        }
        if let Some(i) = input.encoders.iter().position(|v| !v.is_finite()) {
            return Err(FitError::Input(format!(
                "the encoder value of joint '{}' is {}",
                robot.joints[robot.actuated[i]].name, input.encoders[i]
            )));
        }
        let tracked = self.params.mode == Mode::Tracked;
        // The prior: the encoders, plus what is known of their bias; an external camera's
        // recorded pose, plus what is known of its error.
        let n_params = n + if self.external { CAMERA_PARAMETERS } else { 0 };
        out.prior_centre.clear();
        out.prior_centre.extend_from_slice(input.encoders);
        out.prior_centre.resize(n_params, 0.0);
        self.prior_sigma.resize(n_params, 0.0);
        let mut follows = false;
        if tracked {
            let previous = self.tracker.predict(
                input.seq,
                input.time_ns,
                input.encoders,
                &mut out.prior_centre,
                &mut self.prior_sigma,
            );
            if let Some(p) = previous {
                self.start.0.copy_from_slice(p);
                follows = true;
            }
        } else {
            self.prior_sigma[..n].fill(self.params.votes.prior_sigma_rad);
            if self.external {
                let b = &self.params.bias;
                self.prior_sigma[n..n + 3].fill(b.camera_initial_sigma_m);
                self.prior_sigma[n + 3..].fill(b.camera_initial_sigma_rad);
            }
        }
        self.theta0.0.copy_from_slice(&out.prior_centre[..n]);
        let prior_camera = input
            .camera_pose
            .map(|p| corrected_camera(p, &out.prior_centre[n..]));
        out.camera_pose = prior_camera.filter(|_| self.external);
        self.corrector.correct_into(
            robot,
            &self.theta0,
            input.estimates,
            prior_camera.as_ref(),
            &mut out.votes,
        )?;
        out.votes_accepted = out.votes.status != CorrectStatus::NotEnoughEstimates
            && out.votes.residual_m <= self.params.max_votes_residual_m;
        out.config.0.clear();
        out.source = if out.votes_accepted {
            out.config.0.extend_from_slice(&out.votes.config.0);
            Source::Votes
        } else {
            out.config.0.extend_from_slice(&out.prior_centre[..n]);
            Source::Encoders
        };
        out.dense_ran = false;
        out.dense_skipped = None;
        if let (Some(fit), Some(depth), Some(labels)) =
            (self.dense.as_mut(), input.depth, input.labels)
        {
            if !follows {
                self.start.0.copy_from_slice(&out.config.0);
            }
            let frame = crate::dense::FitFrame {
                depth,
                labels,
                estimates: input.estimates,
                camera_pose: input.camera_pose,
            };
            let prior = crate::dense::Prior {
                centre: &out.prior_centre,
                sigma: &self.prior_sigma,
                information: tracked.then(|| self.tracker.prior_information()),
            };
            let budget = if follows {
                self.params.tracking_evaluations
            } else if tracked {
                self.params.fresh_evaluations
            } else {
                self.params.dense.evaluations
            };
            match fit.fit_with_budget(robot, &frame, &self.start, &prior, budget, &mut out.dense) {
                Ok(()) => {
                    out.dense_ran = true;
                    if out.dense.status == DenseStatus::Accepted {
                        out.config.0.copy_from_slice(&out.dense.config.0);
                        if self.external {
                            out.camera_pose = out.dense.camera_pose;
                        }
                        out.source = Source::Dense;
                    }
                    if tracked {
                        self.tracker.update(
                            input.encoders,
                            &out.prior_centre,
                            &self.prior_sigma,
                            &out.dense,
                        );
                    }
                }
                // A depth frame or label grid that the fit cannot use costs the frame its dense
                // fit, not its pose: the votes' result (or the encoders) stands.
                Err(FitError::Input(why)) => out.dense_skipped = Some(why),
                Err(e) => return Err(e),
            }
        }
        out.bias.clear();
        out.bias.extend_from_slice(&self.tracker.bias()[..n]);
        out.bias_sigma.clear();
        out.bias_sigma.extend(self.tracker.sigma().take(n));
        out.camera_correction.clear();
        out.camera_correction
            .extend_from_slice(&self.tracker.bias()[n..]);
        out.camera_sigma.clear();
        out.camera_sigma.extend(self.tracker.sigma().skip(n));
        Ok(())
    }
}
