//! Scenes, motion, encoders and configuration checks of the synthetic-data generator.

use armpose_robot::{JointConfig, Shape};
use armpose_synth::motion::Trajectory;
use armpose_synth::room::sample_room;
use armpose_synth::{Generator, SynthConfig, SynthError};
use rand::SeedableRng;

fn robot() -> armpose_robot::Robot {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/dual_wam");
    armpose_robot::Robot::load(dir).unwrap()
}

#[test]
fn bad_numbers_are_refused_before_any_work() {
    let robot = robot();
    let ok = SynthConfig::defaults_for(&robot);
    ok.validate().unwrap();
    let mut c = ok.clone();
    c.encoders.bias_sigma_deg = f64::NAN;
    assert!(
        matches!(Generator::new(&robot, c), Err(SynthError::Config(m)) if m.contains("encoder bias"))
    );
    let mut c = ok.clone();
    c.motion.perturbation = -0.1;
    assert!(matches!(c.validate(), Err(SynthError::Config(_))));
    let mut c = ok.clone();
    c.frames = 0;
    assert!(c.validate().is_err());
    let mut c = ok;
    c.sensor.range_m = Some((2.0, 1.0));
    assert!(c.validate().is_err());
}

#[test]
fn motion_stays_inside_the_limits_and_moves() {
    let robot = robot();
    let cfg = SynthConfig::defaults_for(&robot);
    let traj = Trajectory::new(&robot, &cfg.motion, 7, &[]);
    let base = JointConfig::mid_range(&robot);
    let (a, b) = (traj.at(0, 0.0, &base), traj.at(10, 10.0, &base));
    for q in [&a, &b] {
        for (v, &j) in q.0.iter().zip(&robot.actuated) {
            let (lo, hi) = robot.joints[j].limits;
            assert!(
                *v >= lo && *v <= hi,
                "{} = {v} outside [{lo}, {hi}]",
                robot.joints[j].name
            );
        }
    }
    let moved: f64 = a.0.iter().zip(&b.0).map(|(x, y)| (x - y).abs()).sum();
    assert!(
        moved > 0.5,
        "10 s of motion moved the joints by only {moved} rad in all"
    );
    // The same frame twice: the same pose (every frame is a function of the seed and its index).
    assert_eq!(traj.at(3, 3.0, &base), traj.at(3, 3.0, &base));
}

#[test]
fn furniture_keeps_out_of_the_robot_and_walls_stand_beyond() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for _ in 0..20 {
        let shapes = sample_room(&mut rng, 1.5);
        // Floor + 4 walls + 2 chairs (6 boxes each) + table (5) + closet (1) + shelf (8).
        assert_eq!(shapes.len(), 5 + 12 + 5 + 1 + 8);
        for v in &shapes[5..] {
            let t = v.origin.translation.vector;
            assert!(
                t.x.hypot(t.y) > 1.5 - 0.05,
                "furniture box at {t:?} inside the keep-out radius"
            );
        }
        for v in &shapes[1..5] {
            let t = v.origin.translation.vector;
            assert!(t.x.abs().max(t.y.abs()) > 1.5 + 0.8 - 1e-9, "wall at {t:?}");
            assert!(matches!(v.shape, Shape::Box { .. }));
        }
    }
}

#[test]
fn encoders_carry_the_sequence_bias() {
    let robot = robot();
    let mut cfg = SynthConfig::defaults_for(&robot);
    cfg.intrinsics = armpose_render::Intrinsics::xtion_scaled(80, 60);
    let g = Generator::new(&robot, cfg).unwrap();
    let (f0, f1) = (g.frame(0).unwrap(), g.frame(1).unwrap());
    let err = |f: &armpose_synth::SynthFrame| -> Vec<f64> {
        f.encoders
            .0
            .iter()
            .zip(&f.truth.0)
            .map(|(e, t)| e - t)
            .collect()
    };
    let (e0, e1) = (err(&f0), err(&f1));
    // About 3 degrees of bias per joint, the same in both frames up to 0.1 degree noise.
    let mean_abs = e0.iter().map(|e| e.abs()).sum::<f64>() / e0.len() as f64;
    assert!(
        mean_abs > 0.5f64.to_radians() && mean_abs < 8f64.to_radians(),
        "mean |bias| {} deg",
        mean_abs.to_degrees()
    );
    for (a, b) in e0.iter().zip(&e1) {
        assert!(
            (a - b).abs() < 1f64.to_radians(),
            "bias changed between frames: {a} vs {b}"
        );
    }
}

/// The same small, ideal, empty-room sequence with and without occluders.
fn occluded_pair(
    occluders: armpose_synth::OccluderConfig,
) -> (Generator<'static>, Generator<'static>) {
    let robot: &'static armpose_robot::Robot = Box::leak(Box::new(robot()));
    let mut cfg = SynthConfig::defaults_for(robot);
    cfg.intrinsics = armpose_render::Intrinsics::xtion_scaled(160, 120);
    cfg.sensor = armpose_render::SensorModel::ideal();
    cfg.background = armpose_synth::Background::None;
    cfg.seed = 4;
    let mut with = cfg.clone();
    with.occluders = occluders;
    (
        Generator::new(robot, cfg).unwrap(),
        Generator::new(robot, with).unwrap(),
    )
}

/// Occluders hide robot pixels only by standing in front of them: each pixel the robot loses is
/// nearer the camera than the robot was there, no robot pixel appears or changes, and the truth
/// and the encoders stay as they were.
#[test]
fn occluders_hide_the_robot_by_standing_in_front_of_it() {
    let robot_label = |l: u8| l >= armpose_robot::label::ROBOT_STATIC;
    for (what, occ) in [
        (
            "3 occluders",
            armpose_synth::OccluderConfig {
                count: 3,
                held_object: false,
            },
        ),
        (
            "the held object",
            armpose_synth::OccluderConfig {
                count: 0,
                held_object: true,
            },
        ),
    ] {
        let held = occ.held_object;
        let (plain, occluded) = occluded_pair(occ);
        let (mut robot_px, mut hidden) = (0usize, 0usize);
        // The held object can only hide what is near the hand: the parts of the links from the
        // one before the first wrist joint on.
        let r = robot();
        let wrist = r.parts.roles["wrist"][0];
        let mut hand_links = vec![r.joints[wrist].child, r.joints[wrist].parent];
        for j in &r.joints {
            if hand_links[..].contains(&j.parent) {
                hand_links.push(j.child);
            }
        }
        let near_hand: Vec<u8> = r
            .parts
            .parts
            .iter()
            .enumerate()
            .filter(|(_, p)| p.links.iter().any(|l| hand_links.contains(l)))
            .map(|(k, _)| armpose_robot::label::FIRST_PART + k as u8)
            .collect();
        for i in [0, 20, 45, 70] {
            let (a, b) = (plain.frame(i).unwrap(), occluded.frame(i).unwrap());
            assert_eq!(a.truth, b.truth, "{what}: frame {i}: the truth changed");
            assert_eq!(
                a.encoders, b.encoders,
                "{what}: frame {i}: the encoders changed"
            );
            for p in 0..a.image.labels.len() {
                let (la, lb) = (a.image.labels[p], b.image.labels[p]);
                let (da, db) = (a.image.depth[p], b.image.depth[p]);
                if robot_label(lb) {
                    assert!(
                        la == lb && da == db,
                        "{what}: frame {i} pixel {p}: robot pixel changed ({la} at {da} m -> {lb} at {db} m)"
                    );
                }
                if robot_label(la) {
                    robot_px += 1;
                    if !robot_label(lb) {
                        hidden += 1;
                        assert!(
                            !held || near_hand.contains(&la),
                            "{what}: frame {i}: the held object hid label {la}, far from the hand"
                        );
                        assert_eq!(
                            lb,
                            armpose_robot::label::BACKGROUND,
                            "{what}: frame {i}: an occluder is background"
                        );
                        assert!(
                            db > 0.0 && db < da,
                            "{what}: frame {i} pixel {p}: hidden robot pixel at {da} m, occluder at {db} m"
                        );
                    }
                }
            }
        }
        let share = hidden as f64 / robot_px as f64;
        eprintln!(
            "{what}: {:.1} % of the robot's pixels hidden",
            100.0 * share
        );
        let least = if held { 0.001 } else { 0.02 };
        assert!(
            share > least && share < 0.8,
            "{what}: {hidden} of {robot_px} robot pixels hidden"
        );
    }
}

#[test]
fn a_held_object_needs_a_wrist_role_and_says_so() {
    let panda = armpose_robot::Robot::load(armpose_models::PANDA_URDF).unwrap();
    let mut cfg = SynthConfig::defaults_for(&panda);
    cfg.occluders.held_object = true;
    match Generator::new(&panda, cfg) {
        Err(SynthError::Config(m)) => {
            assert!(m.contains("wrist") && m.contains(&panda.name), "{m}")
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a robot without a wrist role got a held object"),
    }
}

#[test]
fn a_camera_pose_error_moves_the_recorded_pose_only_and_by_the_amount_asked() {
    use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
    let panda = armpose_robot::Robot::load(armpose_models::PANDA_URDF).unwrap();
    let mut clean = SynthConfig::defaults_for(&panda);
    clean.intrinsics = armpose_dataset::Intrinsics::xtion_scaled(160, 120);
    clean.camera_every = 3;
    let mut off = clean.clone();
    off.camera_pose_error = armpose_synth::CameraPoseError {
        translation_mm: 10.0,
        rotation_deg: 1.0,
    };
    let iso = |p: &armpose_dataset::PoseRecord| {
        let [x, y, z, w] = p.rotation_xyzw;
        Isometry3::from_parts(
            Translation3::from(nalgebra::Vector3::from(p.translation)),
            UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        )
    };
    let (g_clean, g_off) = (
        Generator::new(&panda, clean).unwrap(),
        Generator::new(&panda, off).unwrap(),
    );
    let mut errors = Vec::new();
    for i in [0, 1, 4, 8] {
        let (a, b) = (g_clean.frame(i).unwrap(), g_off.frame(i).unwrap());
        assert_eq!(
            a.image.depth_mm(),
            b.image.depth_mm(),
            "frame {i}: the images changed"
        );
        let (ra, rb) = (
            armpose_synth::write::frame_record(&panda, &a),
            armpose_synth::write::frame_record(&panda, &b),
        );
        assert_eq!(ra.truth, rb.truth, "frame {i}: the truth changed");
        assert_eq!(ra.camera_pose, Some(ra.truth.as_ref().unwrap().camera_pose));
        let truth = iso(&rb.truth.as_ref().unwrap().camera_pose);
        let recorded = iso(rb.camera_pose.as_ref().unwrap());
        let e = truth.inverse() * recorded;
        assert!(
            (e.translation.vector.norm() - 0.010).abs() < 1e-9,
            "frame {i}: translation error {} m",
            e.translation.vector.norm()
        );
        assert!(
            (e.rotation.angle().to_degrees() - 1.0).abs() < 1e-7,
            "frame {i}: rotation error {} deg",
            e.rotation.angle().to_degrees()
        );
        errors.push(e);
    }
    // One calibration error for the whole sequence, whatever the camera's pose.
    for e in &errors[1..] {
        assert!((e.translation.vector - errors[0].translation.vector).norm() < 1e-9);
        assert!(e.rotation.angle_to(&errors[0].rotation) < 1e-9);
    }
    // A camera on the robot has no recorded pose to be off.
    let robot = robot();
    let mut c = SynthConfig::defaults_for(&robot);
    c.camera_pose_error.translation_mm = 5.0;
    match Generator::new(&robot, c) {
        Err(SynthError::Config(m)) => assert!(m.contains("external camera"), "{m}"),
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a robot-carried camera took a camera pose error"),
    }
}
