//! The pose estimator on frames it cannot use: the pose falls back to the joint-estimate
//! correction or the encoders, says so, and is never the dense fit's.

use armpose_fit::{
    DepthImage, EstimatorParams, FrameInput, LabelGrid, Mode, PoseEstimator, Source,
};
use armpose_robot::{JointConfig, Robot, label};

fn dual_wam() -> Robot {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/dual_wam");
    Robot::load(&dir).unwrap()
}

fn frame<'a>(
    encoders: &'a [f64],
    estimates: &'a [Option<armpose_robot::JointObservation>],
    depth: &'a [u16],
    labels: &'a [u8],
) -> FrameInput<'a> {
    FrameInput {
        seq: 0,
        time_ns: 0,
        encoders,
        estimates,
        depth: Some(DepthImage {
            camera: armpose_robot::Intrinsics {
                width: 640,
                height: 480,
                fx: 580.0,
                fy: 580.0,
                cx: 320.0,
                cy: 240.0,
            },
            depth_mm: depth,
        }),
        labels: Some(LabelGrid {
            width: 320,
            height: 240,
            stride: 2,
            labels,
        }),
        camera_pose: None,
    }
}

#[test]
fn garbage_depth_gives_the_encoders_and_never_the_dense_fit() {
    let robot = dual_wam();
    for mode in [Mode::Dense, Mode::Tracked] {
        let mut est = PoseEstimator::new(
            &robot,
            EstimatorParams {
                mode,
                ..EstimatorParams::default()
            },
        )
        .unwrap();
        let mut out = PoseEstimator::empty_estimate(&robot);
        let encoders = JointConfig::mid_range(&robot).0;
        let none = vec![None; robot.parts.estimated.len()];
        let robot_labels = vec![label::FIRST_PART; 320 * 240];
        // A flat wall that the classifier called robot everywhere.
        let wall = vec![1500u16; 640 * 480];
        est.estimate_into(
            &robot,
            &frame(&encoders, &none, &wall, &robot_labels),
            &mut out,
        )
        .unwrap();
        assert!(out.dense_ran, "{mode:?}");
        assert_ne!(
            out.source,
            Source::Dense,
            "{mode:?}: {:?}",
            out.dense.status
        );
        assert_eq!(out.source, Source::Encoders, "{mode:?}");
        assert_eq!(out.config.0, out.prior_centre, "{mode:?}");
        // No return anywhere.
        let invalid = vec![0u16; 640 * 480];
        est.estimate_into(
            &robot,
            &frame(&encoders, &none, &invalid, &robot_labels),
            &mut out,
        )
        .unwrap();
        assert_eq!(out.source, Source::Encoders, "{mode:?}");
        // A depth frame of the wrong size: no dense fit, said why, and the pose still comes.
        let short = vec![1000u16; 1000];
        est.estimate_into(
            &robot,
            &frame(&encoders, &none, &short, &robot_labels),
            &mut out,
        )
        .unwrap();
        assert!(!out.dense_ran);
        let why = out.dense_skipped.as_deref().unwrap_or_default();
        assert!(why.contains("1000 depth values"), "{why}");
        assert_eq!(out.source, Source::Encoders);
        assert_eq!(out.config.0.len(), robot.actuated.len());
    }
}

#[test]
fn non_finite_encoders_are_an_error_that_names_the_joint() {
    let robot = dual_wam();
    let mut est = PoseEstimator::new(&robot, EstimatorParams::default()).unwrap();
    let mut out = PoseEstimator::empty_estimate(&robot);
    let mut encoders = JointConfig::mid_range(&robot).0;
    encoders[3] = f64::NAN;
    let none = vec![None; robot.parts.estimated.len()];
    let depth = vec![0u16; 640 * 480];
    let labels = vec![1u8; 320 * 240];
    let err = est
        .estimate_into(&robot, &frame(&encoders, &none, &depth, &labels), &mut out)
        .unwrap_err()
        .to_string();
    let name = &robot.joints[robot.actuated[3]].name;
    assert!(err.contains(name.as_str()) && err.contains("NaN"), "{err}");
}
