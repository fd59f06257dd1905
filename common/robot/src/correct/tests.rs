//! The correction's behaviour, through [`Corrector`]'s public calls: exact estimates undo an
//! encoder bias, an outlier does not drag the pose, limits hold, too few or bad inputs, and the
//! default robot's speed.

use std::collections::BTreeMap;
use std::f64::consts::PI;

use nalgebra::{Isometry3, Vector3};

use super::testbot::{
    DESC_HEAD_CAMERA, URDF, exact_params, external_camera, fixed_robot, head_robot, truth,
};
use super::*;
use crate::error::RobotError;
use crate::model::JointKind;

fn biased(q: &JointConfig, deg: f64) -> JointConfig {
    JointConfig(q.0.iter().map(|v| v + deg.to_radians()).collect())
}

fn perfect(
    robot: &Robot,
    q: &JointConfig,
    cam: Option<&Isometry3<f64>>,
) -> Vec<Option<JointObservation>> {
    joint_positions_in_camera(robot, q, cam)
        .unwrap()
        .into_iter()
        .map(|position| {
            Some(JointObservation {
                position,
                confidence: 1.0,
            })
        })
        .collect()
}

fn distances(
    robot: &Robot,
    a: &JointConfig,
    b: &JointConfig,
    cam: Option<&Isometry3<f64>>,
) -> Vec<f64> {
    let pa = joint_positions_in_camera(robot, a, cam).unwrap();
    let pb = joint_positions_in_camera(robot, b, cam).unwrap();
    pa.iter()
        .zip(&pb)
        .map(|(x, y)| (Vector3::from(*x) - Vector3::from(*y)).norm())
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn idx(robot: &Robot, name: &str) -> usize {
    robot.actuated_index[robot.joint(name).unwrap()].unwrap()
}

#[test]
fn perfect_estimates_undo_an_encoder_bias() {
    for (robot, cam) in [
        (head_robot(), None),
        (fixed_robot(), Some(external_camera())),
    ] {
        let cam = cam.as_ref();
        let q_true = truth(&robot);
        let theta0 = biased(&q_true, 3.0);
        let estimates = perfect(&robot, &q_true, cam);
        let mut c = Corrector::new(&robot, exact_params()).unwrap();
        let r = c.correct(&robot, &theta0, &estimates, cam).unwrap();
        assert_eq!(r.status, CorrectStatus::Converged, "{r:?}");
        assert_eq!(r.used, 4);
        assert!(r.initial_residual_m > 0.01, "{r:?}");
        assert!(r.residual_m < 1e-3, "{r:?}");
        let before = distances(&robot, &theta0, &q_true, cam);
        let after = distances(&robot, &r.config, &q_true, cam);
        for (e, d) in after.iter().enumerate() {
            assert!(*d < 0.002, "{}: joint {e} off by {d} m", robot.name);
        }
        assert!(mean(&before) > 0.02, "{before:?}");
        for &i in c.unknowns() {
            let err = (r.config.0[i] - q_true.0[i]).abs().to_degrees();
            assert!(
                err < 0.5,
                "{}: {} off by {err} deg",
                robot.name,
                robot.joints[robot.actuated[i]].name
            );
        }
        // Joints that move nothing observed keep their encoder value.
        for name in ["j4", "finger"] {
            let i = idx(&robot, name);
            assert_eq!(r.config.0[i], theta0.0[i], "{name}");
        }
        // A reused corrector gives the same answer.
        let again = c.correct(&robot, &theta0, &estimates, cam).unwrap();
        assert_eq!(again, r);
    }
}

#[test]
fn an_outlier_does_not_drag_the_pose() {
    let robot = head_robot();
    let q_true = truth(&robot);
    let theta0 = biased(&q_true, 3.0);
    let mut estimates = perfect(&robot, &q_true, None);
    // j3's estimate (a misclassified joint) half a metre off.
    let outlier = 2;
    let o = estimates[outlier].as_mut().unwrap();
    o.position[0] += 0.5;
    let mut c = Corrector::new(&robot, exact_params()).unwrap();
    let r = c.correct(&robot, &theta0, &estimates, None).unwrap();
    assert_eq!(r.used, 4);
    let before = mean(&distances(&robot, &theta0, &q_true, None));
    let after = mean(&distances(&robot, &r.config, &q_true, None));
    assert!(
        after < 0.5 * before,
        "mean joint error {after} m after correction, {before} m from the encoders"
    );
    // The outlier keeps its distance: it was not followed.
    let placed = joint_positions_in_camera(&robot, &r.config, None).unwrap();
    let est = Vector3::from(estimates[outlier].unwrap().position);
    assert!((Vector3::from(placed[outlier]) - est).norm() > 0.45);
    // Without the robust loss's help (a huge scale), the outlier drags the pose much further.
    let mut plain = Corrector::new(
        &robot,
        CorrectParams {
            robust_scale_m: 1e3,
            ..exact_params()
        },
    )
    .unwrap();
    let rp = plain.correct(&robot, &theta0, &estimates, None).unwrap();
    let after_plain = mean(&distances(&robot, &rp.config, &q_true, None));
    assert!(after_plain > 2.0 * after, "{after_plain} vs {after}");
}

#[test]
fn limits_are_respected() {
    let robot = head_robot();
    // The estimates come from j3 = 1.3, beyond its upper limit 1.0, and j1 beyond pi (it is
    // continuous, so unbounded).
    let mut q_beyond = truth(&robot);
    q_beyond.0[idx(&robot, "j3")] = 1.3;
    q_beyond.0[idx(&robot, "j1")] = PI + 0.1;
    let estimates = perfect(&robot, &q_beyond, None);
    let mut theta0 = q_beyond.clone();
    theta0.0[idx(&robot, "j3")] = 0.9;
    theta0.0[idx(&robot, "j1")] = PI + 0.05;
    let mut c = Corrector::new(&robot, exact_params()).unwrap();
    let r = c.correct(&robot, &theta0, &estimates, None).unwrap();
    let j3 = r.config.0[idx(&robot, "j3")];
    assert!(j3 <= 1.0, "j3 = {j3}");
    assert!(j3 > 1.0 - 1e-6, "j3 = {j3}: it should rest on its limit");
    let j1 = r.config.0[idx(&robot, "j1")];
    assert!((j1 - (PI + 0.1)).abs() < 0.01, "j1 = {j1}");
    for (&j, v) in robot.actuated.iter().zip(&r.config.0) {
        let joint = &robot.joints[j];
        if joint.kind != JointKind::Continuous {
            assert!(
                *v >= joint.limits.0 && *v <= joint.limits.1,
                "{}",
                joint.name
            );
        }
    }
    // An encoder reading beyond a limit is clamped too.
    let mut outside = theta0.clone();
    outside.0[idx(&robot, "j3")] = 1.2;
    let r = c.correct(&robot, &outside, &estimates, None).unwrap();
    assert!(r.config.0[idx(&robot, "j3")] <= 1.0);
}

#[test]
fn too_few_estimates_return_the_encoders() {
    let robot = head_robot();
    let q_true = truth(&robot);
    let theta0 = biased(&q_true, 3.0);
    let mut estimates = perfect(&robot, &q_true, None);
    estimates[1] = None;
    estimates[3] = None;
    let mut c = Corrector::new(&robot, exact_params()).unwrap();
    let r = c.correct(&robot, &theta0, &estimates, None).unwrap();
    assert_eq!(r.status, CorrectStatus::NotEnoughEstimates);
    assert_eq!(r.config, theta0);
    assert_eq!(r.iterations, 0);
    assert_eq!(r.used, 2);
    assert_eq!(r.residual_m, r.initial_residual_m);
    // With min_estimates 2 the same input is corrected.
    let mut c2 = Corrector::new(
        &robot,
        CorrectParams {
            min_estimates: 2,
            ..exact_params()
        },
    )
    .unwrap();
    let r2 = c2.correct(&robot, &theta0, &estimates, None).unwrap();
    assert_ne!(r2.status, CorrectStatus::NotEnoughEstimates);
    assert!(r2.residual_m < r2.initial_residual_m);
}

#[test]
fn bad_inputs() {
    let robot = head_robot();
    let q_true = truth(&robot);
    let theta0 = biased(&q_true, 3.0);
    let estimates = perfect(&robot, &q_true, None);
    let mut c = Corrector::new(&robot, exact_params()).unwrap();
    let reference = c.correct(&robot, &theta0, &estimates, None).unwrap();

    // A NaN estimate, or one with zero confidence, counts as missing.
    let mut missing = estimates.clone();
    missing[3] = None;
    let without = c.correct(&robot, &theta0, &missing, None).unwrap();
    assert_eq!(without.used, 3);
    for bad in [
        JointObservation {
            position: [f64::NAN, 0.0, 1.0],
            confidence: 1.0,
        },
        JointObservation {
            position: estimates[3].unwrap().position,
            confidence: 0.0,
        },
        JointObservation {
            position: estimates[3].unwrap().position,
            confidence: f64::NAN,
        },
    ] {
        let mut with_bad = estimates.clone();
        with_bad[3] = Some(bad);
        let r = c.correct(&robot, &theta0, &with_bad, None).unwrap();
        assert_eq!(r, without, "{bad:?}");
        assert!(r.residual_m.is_finite());
    }
    assert_eq!(reference.used, 4);

    // Wrong lengths.
    match c.correct(&robot, &theta0, &estimates[..3], None) {
        Err(RobotError::EstimateCount {
            expected: 4,
            got: 3,
            ..
        }) => {}
        other => panic!("expected EstimateCount, got {other:?}"),
    }
    let short = JointConfig(theta0.0[..3].to_vec());
    match c.correct(&robot, &short, &estimates, None) {
        Err(RobotError::ConfigLength { expected, got: 3 }) => {
            assert_eq!(expected, robot.actuated.len())
        }
        other => panic!("expected ConfigLength, got {other:?}"),
    }
    // A NaN encoder value is an error naming the joint.
    let mut nan = theta0.clone();
    nan.0[idx(&robot, "j2")] = f64::NAN;
    match c.correct(&robot, &nan, &estimates, None) {
        Err(e @ RobotError::NonFiniteInput { .. }) => {
            assert!(e.to_string().contains("j2"), "{e}")
        }
        other => panic!("expected NonFiniteInput, got {other:?}"),
    }
    // No camera link and no camera pose: an error naming the robot.
    let fixed = fixed_robot();
    let mut cf = Corrector::new(&fixed, exact_params()).unwrap();
    match cf.correct(&fixed, &theta0, &estimates, None) {
        Err(e @ RobotError::NoCameraPose { .. }) => {
            assert!(e.to_string().contains("testbot"), "{e}")
        }
        other => panic!("expected NoCameraPose, got {other:?}"),
    }
    assert!(matches!(
        joint_positions_in_camera(&fixed, &theta0, None),
        Err(RobotError::NoCameraPose { .. })
    ));
    // A corrector refuses another robot, and the same robot with another camera setup.
    let other = Robot::from_text(
        "test/otherbot",
        &URDF.replace("testbot", "otherbot"),
        Some(DESC_HEAD_CAMERA),
    )
    .unwrap();
    for wrong in [&other, &fixed] {
        match c.correct(wrong, &theta0, &estimates, Some(&external_camera())) {
            Err(e @ RobotError::CorrectorRobot { .. }) => {
                assert!(e.to_string().contains("testbot"), "{e}")
            }
            other => panic!("expected CorrectorRobot, got {other:?}"),
        }
    }
    // Bad parameters.
    assert!(matches!(
        Corrector::new(
            &robot,
            CorrectParams {
                prior_sigma_rad: 0.0,
                ..exact_params()
            }
        ),
        Err(RobotError::CorrectParams(_))
    ));
}

/// The default robot (30 estimated joints, 24 actuated): a correction is well under 2 ms in
/// release builds.
#[test]
fn default_robot_is_fast() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/dual_wam");
    let robot = Robot::load(&dir).unwrap();
    assert_eq!(robot.parts.estimated.len(), 30);
    // A pose inside the synthetic-data motion ranges, the head at its first camera pose.
    let mut named: BTreeMap<String, f64> = robot
        .synth_hints
        .motion_ranges_deg
        .iter()
        .map(|(n, [lo, hi])| (n.clone(), (0.3 * lo + 0.7 * hi).to_radians()))
        .collect();
    if let Some(pose) = robot.synth_hints.camera_poses.first() {
        for (n, v) in pose {
            named.insert(n.clone(), v.to_radians());
        }
    }
    let q_true = JointConfig::from_named(&robot, &JointConfig::mid_range(&robot), &named).unwrap();
    let theta0 = biased(&q_true, 3.0);
    // Estimates with a deterministic ~1 cm error.
    let mut estimates = perfect(&robot, &q_true, None);
    for (e, o) in estimates.iter_mut().enumerate() {
        let o = o.as_mut().unwrap();
        for k in 0..3 {
            o.position[k] += 0.01 * (((e * 3 + k) as f64) * 1.7).sin();
        }
        o.confidence = 0.5 + 0.5 * ((e as f64) * 0.9).cos().abs();
    }
    let mut c = Corrector::new(&robot, exact_params()).unwrap();
    let mut times = Vec::new();
    let mut result = None;
    for _ in 0..30 {
        let t = std::time::Instant::now();
        let r = c.correct(&robot, &theta0, &estimates, None).unwrap();
        times.push(t.elapsed().as_secs_f64());
        result = Some(r);
    }
    let r = result.unwrap();
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    eprintln!(
        "default robot: {} unknowns, {} iterations, {:?}, residual {:.4} m -> {:.4} m, median {:.0} us",
        c.unknowns().len(),
        r.iterations,
        r.status,
        r.initial_residual_m,
        r.residual_m,
        median * 1e6
    );
    assert_eq!(r.used, 30);
    let before = mean(&distances(&robot, &theta0, &q_true, None));
    let after = mean(&distances(&robot, &r.config, &q_true, None));
    assert!(after < 0.5 * before, "{after} vs {before}");
    if !cfg!(debug_assertions) {
        assert!(median < 2e-3, "median {median} s");
    }
}
