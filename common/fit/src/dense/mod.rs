//! The dense fit: the joint configuration whose model surface explains the robot's depth pixels.
//!
//! Cost over the adjusted joints `theta`, minimised by damped Gauss-Newton (Levenberg-Marquardt)
//! with a fixed budget of cost evaluations, re-associating every evaluation:
//!
//! ```text
//! F(theta) = 1/2 sum_i  w_d  huber(sdf_L(i)(x_i))                 observed robot points
//!          + 1/2 sum_s  w_f  huber(dt(pi(s)) z_s / f)              model surface seen as free space
//!          + 1/2 sum_j  c_j  cauchy(|p_j(theta) - p_hat_j|) / s_e^2 joint estimates (weak)
//!          + 1/2 sum_k  (theta_k - mu_k)^2 / sigma_k^2            encoder prior
//! ```
//!
//! - Observed points: robot-labelled pixels back-projected to 3D, each associated with the link
//!   whose signed-distance grid gives it the smallest distance at the current pose (the labels
//!   choose the pixels, not the link); points farther than `outlier_m` from every link count a
//!   constant cost (they are not the robot's). A pixel whose label most of its neighbours do not
//!   share is not used: part borders and objects the forest has never seen (something in front of
//!   the arm) come out as a speckle of parts, which would pull the arm onto them. The residual is
//!   the point's signed distance (point-to-plane to first order), its Jacobian `-n . v(x)`, the
//!   surface normal against the velocity that the joints give a point of the link at `x`,
//!   relative to the camera.
//! - Free space (the "negative information" of DART-style trackers): points sampled once on each
//!   link's surface are projected into the image; one that faces the camera and lands on a pixel
//!   that saw something farther away (not the robot, not hidden behind a nearer surface) costs its
//!   image distance to the nearest robot pixel, in metres at its depth. This pulls the model's
//!   silhouette into the observed one and keeps an arm from being fitted into a wall.
//! - The joint estimates of the vote stage keep the fit in the right basin; the encoder prior
//!   (centred on the encoders, or the encoders plus a learned bias) holds joints that the image
//!   does not see.
//!
//! - An external camera (one the robot does not carry) has a recorded pose that a calibration left
//!   off by millimetres and a fraction of a degree. Given a prior for it, the fit adjusts it too:
//!   six more unknowns `c` (translation in metres, then rotation vector in radians, both in the
//!   camera frame), the camera being at `recorded * exp(c)`. What tells the camera's motion from
//!   the joints' is the robot's static links (its base), whose pixels (labelled body) then join
//!   the observed points.
//!
//! The fit ends after `evaluations` cost evaluations whatever happens, so that its time is bounded
//! and its result is deterministic for a given frame. Its verdict ([`DenseStatus`]) says whether
//! the final residuals are plausible.
//!
//! The code: `params` (the settings), `inputs` (what a frame and the prior give), `result`,
//! `model` (the per-robot set-up: distance grids, chains, surface samples), `checks` (of the
//! inputs), `points` (the observed points), `free_space`, `cost` (the terms and their normal
//! equations) and `solver` (the damped Gauss-Newton loop and the verdict).

mod checks;
mod cost;
mod free_space;
mod inputs;
mod model;
mod params;
mod points;
mod result;
mod solver;

pub use inputs::{CAMERA_PARAMETERS, DepthImage, FitFrame, LabelGrid, Prior, corrected_camera};
pub use model::DenseFit;
pub use params::DenseParams;
pub use result::{DenseResult, DenseStatus};
