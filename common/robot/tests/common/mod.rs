//! Helpers shared by the integration tests (not a test binary itself).
#![allow(
    dead_code,
    reason = "each test binary uses its own share of the helpers"
)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use armpose_robot::{JointConfig, Robot};
use nalgebra::{Point3, Vector3};

/// The workspace root (this crate lives in `<workspace>/common/robot`).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .expect("workspace root")
}

/// The default robot's directory.
pub fn dual_wam_dir() -> PathBuf {
    workspace().join("models/dual_wam")
}

/// The default robot, loaded from its directory (URDF + armpose.toml).
pub fn dual_wam() -> Robot {
    Robot::load(dual_wam_dir()).unwrap_or_else(|e| panic!("loading the default robot: {e}"))
}

/// A configuration with the named actuated joints set (degrees), everything else zero.
pub fn config_deg(robot: &Robot, values: &[(&str, f64)]) -> JointConfig {
    let named: BTreeMap<String, f64> = values
        .iter()
        .map(|(n, v)| (n.to_string(), v.to_radians()))
        .collect();
    JointConfig::from_named(robot, &JointConfig::zeros(robot), &named)
        .unwrap_or_else(|e| panic!("{e}"))
}

pub fn assert_point(what: &str, got: Point3<f64>, want: [f64; 3], tol: f64) {
    let want = Point3::new(want[0], want[1], want[2]);
    let err = (got - want).norm();
    assert!(
        err <= tol,
        "{what}: got ({:.6}, {:.6}, {:.6}), want ({:.6}, {:.6}, {:.6}), error {err:.2e}",
        got.x,
        got.y,
        got.z,
        want.x,
        want.y,
        want.z
    );
}

pub fn assert_vec(what: &str, got: Vector3<f64>, want: [f64; 3], tol: f64) {
    let want = Vector3::new(want[0], want[1], want[2]);
    let err = (got - want).norm();
    assert!(
        err <= tol,
        "{what}: got ({:.6}, {:.6}, {:.6}), want ({:.6}, {:.6}, {:.6}), error {err:.2e}",
        got.x,
        got.y,
        got.z,
        want.x,
        want.y,
        want.z
    );
}

/// A tiny deterministic linear congruential generator (Knuth's MMIX constants).
pub struct Lcg(pub u64);

impl Lcg {
    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
}

/// A configuration strictly inside every actuated joint's limits (5 % margin each side).
pub fn random_config(robot: &Robot, rng: &mut Lcg) -> JointConfig {
    JointConfig(
        robot
            .actuated
            .iter()
            .map(|&j| {
                let (lo, hi) = robot.joints[j].limits;
                let m = 0.05 * (hi - lo);
                rng.range(lo + m, hi - m)
            })
            .collect(),
    )
}
