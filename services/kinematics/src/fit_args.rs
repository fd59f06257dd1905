//! The dense fit's options on a command line.

/// The dense fit's budget on a command line: the kinematics stage's and `armpose eval`'s, so that
/// both run the same fit.
#[derive(Debug, Clone, clap::Args)]
pub struct FitArgs {
    /// Dense fit: cost evaluations per frame (its fixed budget).
    #[arg(long, default_value_t = armpose_fit::DenseParams::default().evaluations,
          value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub fit_evaluations: u32,
    /// Dense fit: robot pixels used at most (an even subsample, an equal share per part).
    #[arg(long, default_value_t = armpose_fit::DenseParams::default().max_points,
          value_parser = armpose_stage::values::count(1, 10_000_000))]
    pub fit_points: usize,
    /// Dense fit: cost evaluations when it starts from the previous frame's pose (tracked).
    #[arg(long, default_value_t = armpose_fit::EstimatorParams::default().tracking_evaluations,
          value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub tracking_evaluations: u32,
    /// Dense fit: cost evaluations of a tracked fit that cannot start from a recent pose.
    #[arg(long, default_value_t = armpose_fit::EstimatorParams::default().fresh_evaluations,
          value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub fresh_evaluations: u32,
}

impl FitArgs {
    /// Writes the options into `params`.
    pub fn apply(&self, params: &mut armpose_fit::EstimatorParams) {
        params.dense.evaluations = self.fit_evaluations;
        params.dense.max_points = self.fit_points;
        params.tracking_evaluations = self.tracking_evaluations;
        params.fresh_evaluations = self.fresh_evaluations;
    }
}
