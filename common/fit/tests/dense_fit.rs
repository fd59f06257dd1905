//! The dense fit against frames of the default robot rendered by the project's rasteriser (which
//! draws tessellated primitives: an implementation independent of the fit's analytic distance
//! grids): from a start 5 degrees off, it recovers the arm's angles; garbage depth is rejected.
//!
//! `FIT_*` environment variables (`FIT_AMP`, `FIT_HEAD`, `FIT_EVALS`, `FIT_POINTS`, `FIT_VOXEL`, ...)
//! change the start and the fit's settings for the trials of docs/experiments.md; unset, the
//! tests run and assert with the defaults.

use armpose_fit::{
    BiasParams, BiasTracker, DenseFit, DenseParams, DenseResult, DenseStatus, DepthImage, FitFrame,
    LabelGrid, Prior,
};
use armpose_render::{DepthCamera, Intrinsics, RenderScene, SensorModel};
use armpose_robot::{JointConfig, JointObservation, Robot};

fn dual_wam() -> Robot {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/dual_wam");
    Robot::load(&dir).unwrap()
}

/// A configuration with the hands in front of the head camera.
fn pose(robot: &Robot) -> JointConfig {
    let mut q = JointConfig::zeros(robot);
    let set = |q: &mut JointConfig, name: &str, deg: f64| {
        let j = robot.joint(name).unwrap();
        let i = robot.actuated_index[j].unwrap();
        q.0[i] = deg.to_radians();
    };
    // A frame of the synthetic training trajectory: both hands in view.
    let angles = [
        ("left_j1", -2.0),
        ("left_j2", 85.0),
        ("left_j3", 31.0),
        ("left_j4", 19.0),
        ("left_j5", -5.0),
        ("left_j6", 65.0),
        ("left_j7", 58.0),
        ("left_f1_spread", 80.0),
        ("left_f1_prox", 60.0),
        ("left_f2_prox", 25.0),
        ("left_f3_prox", 75.0),
        ("right_j1", -42.0),
        ("right_j2", 39.0),
        ("right_j3", -57.0),
        ("right_j4", 85.0),
        ("right_j5", -13.0),
        ("right_j6", -42.0),
        ("right_j7", 94.0),
        ("right_f1_spread", 120.0),
        ("right_f1_prox", 15.0),
        ("right_f2_prox", 120.0),
        ("right_f3_prox", 90.0),
        ("head_pan", -10.0),
        ("head_tilt", 40.0),
    ];
    for (name, deg) in angles {
        set(&mut q, name, deg);
    }
    q
}

/// The frame at `q`: depth (mm) and the full-resolution part labels.
fn render(robot: &Robot, q: &JointConfig, sensor: SensorModel) -> (Vec<u16>, Vec<u8>, Intrinsics) {
    let intr = Intrinsics::xtion();
    let scene = RenderScene::robot(robot);
    let fk = robot.forward(q).unwrap();
    let cam = fk.links[robot.camera_link.unwrap()];
    let camera = DepthCamera::new(intr, sensor);
    let img = camera.capture(&scene, &scene.world_poses(&fk), &cam, 3, 0);
    (img.depth_mm(), img.labels.clone(), intr)
}

/// The labels on the stride grid.
fn grid(labels: &[u8], intr: &Intrinsics, stride: u32) -> (Vec<u8>, u32, u32) {
    let (w, h) = (intr.width.div_ceil(stride), intr.height.div_ceil(stride));
    let mut out = Vec::with_capacity((w * h) as usize);
    for gy in 0..h {
        for gx in 0..w {
            out.push(labels[((gy * stride) * intr.width + gx * stride) as usize]);
        }
    }
    (out, w, h)
}

fn arm_joints(robot: &Robot) -> Vec<(String, usize)> {
    robot
        .actuated
        .iter()
        .enumerate()
        .map(|(i, &j)| (robot.joints[j].name.clone(), i))
        .filter(|(n, _)| {
            let j = n
                .strip_prefix("left_j")
                .or_else(|| n.strip_prefix("right_j"));
            j.is_some_and(|k| matches!(k, "1" | "2" | "3" | "4" | "5" | "6" | "7"))
        })
        .collect()
}

#[expect(
    clippy::too_many_arguments,
    reason = "a test helper: the frame, the start and the prior spelled out"
)]
fn fit_frame(
    robot: &Robot,
    fit: &mut DenseFit,
    depth: &[u16],
    labels: &[u8],
    intr: &Intrinsics,
    start: &JointConfig,
    centre: &[f64],
    sigma: &[f64],
    estimates: &[Option<JointObservation>],
    information: Option<&nalgebra::DMatrix<f64>>,
) -> DenseResult {
    let stride = 2;
    let (g, gw, gh) = grid(labels, intr, stride);
    let frame = FitFrame {
        depth: DepthImage {
            camera: *intr,
            depth_mm: depth,
        },
        labels: LabelGrid {
            width: gw,
            height: gh,
            stride,
            labels: &g,
        },
        estimates,
        camera_pose: None,
    };
    let mut out = DenseResult::default();
    fit.fit_into(
        robot,
        &frame,
        start,
        &Prior {
            centre,
            sigma,
            information,
        },
        &mut out,
    )
    .unwrap();
    out
}

/// Every arm joint 5 degrees off (alternating signs), the head 2 degrees.
fn perturbed(robot: &Robot, q: &JointConfig) -> JointConfig {
    let mut p = q.clone();
    for (k, (_, i)) in arm_joints(robot).iter().enumerate() {
        let amp: f64 = std::env::var("FIT_AMP")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(5.0);
        let flip = std::env::var("FIT_FLIP").is_ok();
        p.0[*i] += f64::to_radians(if (k % 2 == 0) != flip { amp } else { -amp });
    }
    let head: f64 = std::env::var("FIT_HEAD")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.5);
    for name in ["head_pan", "head_tilt"] {
        let i = robot.actuated_index[robot.joint(name).unwrap()].unwrap();
        p.0[i] += head.to_radians();
    }
    p
}

/// Joint estimates as the vote stage gives them: the true positions, each 2 cm off in a
/// direction of its own.
fn estimates_near(robot: &Robot, truth: &JointConfig) -> Vec<Option<JointObservation>> {
    armpose_robot::joint_positions_in_camera(robot, truth, None)
        .unwrap()
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let a = k as f64 * 2.4;
            let off = [
                a.cos() * 0.8,
                a.sin() * 0.8,
                if k % 2 == 0 { 0.6 } else { -0.6 },
            ];
            Some(JointObservation {
                position: [
                    p[0] + 0.02 * off[0],
                    p[1] + 0.02 * off[1],
                    p[2] + 0.02 * off[2],
                ],
                confidence: 1.0,
            })
        })
        .collect()
}

/// No joint estimates at all.
fn no_estimates(robot: &Robot) -> Vec<Option<JointObservation>> {
    vec![None; robot.parts.estimated.len()]
}

/// Fits a frame from a start 5 degrees off on every arm joint (alternating signs) and 0.5 degrees
/// off on the head, with a prior of 4 degrees centred on that start (the encoders) and joint
/// estimates 2 cm off. Returns per arm joint (name, error after, the image's own sigma), degrees.
fn fit_from_perturbed(sensor: SensorModel) -> Vec<(String, f64, f64)> {
    let robot = dual_wam();
    assert_eq!(arm_joints(&robot).len(), 14);
    let truth = pose(&robot);
    let (depth, labels, intr) = render(&robot, &truth, sensor);
    let start = perturbed(&robot, &truth);
    let sigma = vec![PRIOR_DEG.to_radians(); robot.actuated.len()];
    let t_build = std::time::Instant::now();
    let envf = |k: &str, d: f64| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let d = DenseParams::default();
    let params = DenseParams {
        coarse_scale: envf("FIT_COARSE", d.coarse_scale),
        evaluations: envf("FIT_EVALS", d.evaluations as f64) as u32,
        max_points: envf("FIT_POINTS", d.max_points as f64) as usize,
        associate_every: envf("FIT_ASSOC", d.associate_every as f64) as u32,
        grid: armpose_fit::GridParams {
            voxel_m: envf("FIT_VOXEL", d.grid.voxel_m),
            margin_m: envf("FIT_MARGIN", d.grid.margin_m),
            ..d.grid
        },
        ..d
    };
    let mut fit = DenseFit::new(&robot, params).unwrap();
    eprintln!(
        "grids: {} cells ({:.1} MB), {} surface samples, built in {:.2} s",
        fit.grid_cells(),
        fit.grid_cells() as f64 * 4e-6,
        fit.surface_samples(),
        t_build.elapsed().as_secs_f64()
    );
    let est = estimates_near(&robot, &truth);
    let repeat: usize = std::env::var("FIT_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    for _ in 0..repeat {
        let _ = fit_frame(
            &robot, &mut fit, &depth, &labels, &intr, &start, &start.0, &sigma, &est, None,
        );
    }
    let t0 = std::time::Instant::now();
    let out = fit_frame(
        &robot, &mut fit, &depth, &labels, &intr, &start, &start.0, &sigma, &est, None,
    );
    eprintln!(
        "{} points, {} evaluations in {:.1} ms, inliers {:.3}, rms {:.2} mm, free-space hits {}",
        out.points,
        out.evaluations,
        t0.elapsed().as_secs_f64() * 1e3,
        out.inlier_fraction,
        out.rms_m * 1e3,
        out.free_space_hits
    );
    assert_eq!(out.status, DenseStatus::Accepted);
    arm_joints(&robot)
        .into_iter()
        .map(|(name, i)| {
            let err = (out.config.0[i] - truth.0[i]).to_degrees();
            let seen = out.data_sigma[i].to_degrees();
            eprintln!("  {name}: 5 deg off -> {err:+.3} deg (the image's sigma {seen:.2} deg)");
            (name, err.abs(), seen)
        })
        .collect()
}

/// Joints that the image determines to better than this (its own sigma) are held to the bars.
const DETERMINED_DEG: f64 = 0.5;

/// The prior's sigma in the fits below, degrees: a joint that the image sees no better than this
/// rests on the prior, which is centred on the start.
const PRIOR_DEG: f64 = 4.0;

/// Whether `err` is within `bound` (a NaN is not).
fn within(err: f64, bound: f64) -> bool {
    err.is_finite() && err <= bound
}

/// The largest of `values`, NaN when any is (`f64::max` would pass over a NaN).
fn max_or_nan(values: impl IntoIterator<Item = f64>) -> f64 {
    values.into_iter().fold(0.0, |m, v| {
        if m.is_nan() || v.is_nan() {
            f64::NAN
        } else {
            m.max(v)
        }
    })
}

/// Bounds on a fit's arm errors (degrees), by how well the image determines each joint (its own
/// sigma): each determined joint; each joint seen, but no better than [`DETERMINED_DEG`], and
/// their mean; each joint that the image does not see (sigma beyond [`PRIOR_DEG`]: the prior
/// holds it near its start, and the bound only says it does not go wild).
struct ArmBounds {
    determined: f64,
    partly_seen: f64,
    partly_seen_mean: f64,
    unseen: f64,
}

/// Asserts `rows` (per arm joint: name, error, the image's sigma, degrees) against `bounds`,
/// listing every joint that misses its bound.
fn check_arm(rows: &[(String, f64, f64)], bounds: &ArmBounds) {
    let mut failed = Vec::new();
    let mut partly_seen = Vec::new();
    for (name, err, seen) in rows {
        let (class, bound) = if seen.is_nan() {
            failed.push(format!("{name}: the image's sigma is NaN"));
            continue;
        } else if *seen <= DETERMINED_DEG {
            ("determined", bounds.determined)
        } else if *seen < PRIOR_DEG {
            partly_seen.push(*err);
            ("partly seen", bounds.partly_seen)
        } else {
            ("unseen", bounds.unseen)
        };
        if !within(*err, bound) {
            failed.push(format!(
                "{name} ({class}, sigma {seen:.2} deg): {err:.3} deg off, bound {bound} deg"
            ));
        }
    }
    if !partly_seen.is_empty() {
        let mean = partly_seen.iter().sum::<f64>() / partly_seen.len() as f64;
        if !within(mean, bounds.partly_seen_mean) {
            failed.push(format!(
                "the partly seen joints' mean error: {mean:.3} deg, bound {} deg",
                bounds.partly_seen_mean
            ));
        }
    }
    assert!(failed.is_empty(), "{failed:#?}\n{rows:?}");
}

// From a start 5 degrees off, each bound is the error the fit reaches plus a margin; only the
// unseen joints' is not below the start (what the image does not see stays at the prior).

#[test]
fn an_ideal_frame_gives_back_every_determined_arm_angle_within_a_tenth_of_a_degree() {
    let rows = fit_from_perturbed(SensorModel::ideal());
    // The left hand shows its palm only: its roll (J7) cannot be told from the image.
    assert!(
        rows.iter().filter(|r| r.2 <= DETERMINED_DEG).count() >= 6,
        "{rows:?}"
    );
    check_arm(
        &rows,
        &ArmBounds {
            // Reached: at most 0.081 deg.
            determined: 0.1,
            // Reached: at most 3.62 deg (right J7, sigma 1.7 deg), a mean of 1.35 deg.
            partly_seen: 4.0,
            partly_seen_mean: 2.0,
            // Reached: 5.45 deg (left J7, sigma 11 deg).
            unseen: 6.0,
        },
    );
}

#[test]
fn a_kinect_frame_cuts_every_arm_error_that_the_image_sees_and_the_median_is_within_half_a_degree()
{
    let rows = fit_from_perturbed(SensorModel::kinect());
    let mut errs: Vec<f64> = rows.iter().map(|r| r.1).collect();
    assert!(errs.iter().all(|e| e.is_finite()), "{rows:?}");
    errs.sort_by(f64::total_cmp);
    // Reached: 0.41 deg.
    let median = 0.5 * (errs[6] + errs[7]);
    assert!(median < 0.5, "median arm error {median:.3} deg: {rows:?}");
    check_arm(
        &rows,
        &ArmBounds {
            // Reached: at most 0.79 deg.
            determined: 1.0,
            // Reached: at most 1.57 deg, a mean of 1.13 deg.
            partly_seen: 2.5,
            partly_seen_mean: 1.5,
            // Reached: 4.61 and 5.08 deg (the J7s, sigma 15 and 6 deg).
            unseen: 6.0,
        },
    );
}

#[test]
fn garbage_depth_is_rejected_and_the_start_returned() {
    let robot = dual_wam();
    let truth = pose(&robot);
    let intr = Intrinsics::xtion();
    let n = robot.actuated.len();
    let sigma = vec![0.1; n];
    let mut fit = DenseFit::new(&robot, DenseParams::default()).unwrap();
    // A flat wall 1.5 m away that the classifier called robot everywhere.
    let wall = vec![1500u16; (intr.width * intr.height) as usize];
    let all_robot = vec![armpose_robot::label::FIRST_PART; wall.len()];
    let none = no_estimates(&robot);
    let out = fit_frame(
        &robot, &mut fit, &wall, &all_robot, &intr, &truth, &truth.0, &sigma, &none, None,
    );
    assert_ne!(out.status, DenseStatus::Accepted, "{out:?}");
    assert_eq!(out.config, truth);
    // No return anywhere: not tried.
    let empty = vec![0u16; wall.len()];
    let out = fit_frame(
        &robot, &mut fit, &empty, &all_robot, &intr, &truth, &truth.0, &sigma, &none, None,
    );
    assert_eq!(out.status, DenseStatus::TooFewPoints);
    assert_eq!(out.config, truth);
    // A frame of the wrong size is an error that says so.
    let labels = vec![1u8; wall.len()];
    let (g, gw, gh) = grid(&labels, &intr, 2);
    let short = vec![1000u16; 100];
    let est = vec![None; robot.parts.estimated.len()];
    let frame = FitFrame {
        depth: DepthImage {
            camera: intr,
            depth_mm: &short,
        },
        labels: LabelGrid {
            width: gw,
            height: gh,
            stride: 2,
            labels: &g,
        },
        estimates: &est,
        camera_pose: None,
    };
    let mut out = DenseResult::default();
    let err = fit
        .fit_into(
            &robot,
            &frame,
            &truth,
            &Prior {
                centre: &truth.0,
                sigma: &sigma,
                information: None,
            },
            &mut out,
        )
        .unwrap_err();
    assert!(err.to_string().contains("100 depth values"), "{err}");
}

/// Ideal frames of a moving arm whose encoders carry a constant bias and no noise: the tracked
/// bias converges to the truth.
#[test]
fn the_tracked_bias_converges_to_the_encoders_bias() {
    let robot = dual_wam();
    let n = robot.actuated.len();
    let arm = arm_joints(&robot);
    let mut bias_true = vec![0.0; n];
    for (k, (_, i)) in arm.iter().enumerate() {
        bias_true[*i] = f64::to_radians(if k % 3 == 0 {
            2.5
        } else if k % 3 == 1 {
            -1.5
        } else {
            3.0
        });
    }
    let mut tracker = BiasTracker::new(n, false, BiasParams::default()).unwrap();
    let mut fit = DenseFit::new(&robot, DenseParams::default()).unwrap();
    let base = pose(&robot);
    let (mut centre, mut sigma) = (vec![0.0; n], vec![0.0; n]);
    for f in 0..30u64 {
        let mut truth = base.clone();
        for (k, (_, i)) in arm.iter().enumerate() {
            truth.0[*i] += (0.3 * f as f64 + k as f64).sin() * 4f64.to_radians();
        }
        let encoders: Vec<f64> = truth.0.iter().zip(&bias_true).map(|(t, b)| t - b).collect();
        let (depth, labels, intr) = render(&robot, &truth, SensorModel::ideal());
        let start = tracker
            .predict(f, f * 33_333_333, &encoders, &mut centre, &mut sigma)
            .map(|p| JointConfig(p.to_vec()))
            .unwrap_or_else(|| JointConfig(centre.clone()));
        let est = estimates_near(&robot, &truth);
        let info = tracker.prior_information().clone();
        let out = fit_frame(
            &robot,
            &mut fit,
            &depth,
            &labels,
            &intr,
            &start,
            &centre,
            &sigma,
            &est,
            Some(&info),
        );
        assert_eq!(out.status, DenseStatus::Accepted, "frame {f}");
        tracker.update(&encoders, &centre, &sigma, &out);
    }
    let sigma: Vec<f64> = tracker.sigma().collect();
    let mut determined = 0;
    for (name, i) in &arm {
        let err = (tracker.bias()[*i] - bias_true[*i]).abs().to_degrees();
        let s = sigma[*i].to_degrees();
        eprintln!("  {name}: bias {:.3} deg off, sigma {s:.3} deg", err);
        if s < 0.3 {
            determined += 1;
            assert!(err < 0.05, "{name} bias {err:.3} deg off (sigma {s:.3})");
        } else {
            // A joint the image sees poorly says so: its sigma covers its error.
            assert!(
                err < 3.0 * s,
                "{name}: bias {err:.3} deg off, sigma {s:.3} deg"
            );
        }
    }
    assert!(determined >= 6, "{determined} arm joints determined");
}

/// A box in front of the left forearm that the classifier took for robot parts (a speckle of
/// 4 x 4-pixel patches of every part, as the forest labels an object it has never seen), the
/// fit started 2 degrees off: the arm is not pulled onto the box. Without the speckle filter, it
/// is.
#[test]
fn an_unknown_object_labelled_as_a_speckle_of_parts_does_not_pull_the_arm_onto_it() {
    let robot = dual_wam();
    let truth = pose(&robot);
    let fk = robot.forward(&truth).unwrap();
    let cam = fk.links[robot.camera_link.unwrap()];
    let elbow = fk.joint_point(robot.joint("left_j4").unwrap());
    let eye = nalgebra::Point3::from(cam.translation.vector);
    let centre = eye + (elbow - eye) * 0.7;
    let occluder = armpose_robot::Visual {
        origin: nalgebra::Isometry3::translation(centre.x, centre.y, centre.z),
        shape: armpose_robot::Shape::Box {
            size: [0.14, 0.14, 0.14],
        },
    };
    let scene = RenderScene::robot(&robot).with_static(std::slice::from_ref(&occluder));
    let intr = Intrinsics::xtion();
    let img = DepthCamera::new(intr, SensorModel::ideal()).capture(
        &scene,
        &scene.world_poses(&fk),
        &cam,
        3,
        0,
    );
    let (depth, mut labels) = (img.depth_mm(), img.labels.clone());
    // The box's pixels: background in front of where the robot alone would be seen.
    let plain = render(&robot, &truth, SensorModel::ideal());
    let n_parts = robot.parts.parts.len() as u32;
    let mut speckled = 0;
    for (p, l) in labels.iter_mut().enumerate() {
        if *l == armpose_robot::label::BACKGROUND && plain.0[p] != depth[p] {
            let (x, y) = (p as u32 % intr.width / 4, p as u32 / intr.width / 4);
            let h = x.wrapping_mul(2_654_435_761) ^ y.wrapping_mul(40_503);
            *l = armpose_robot::label::FIRST_PART
                + (h.wrapping_mul(2_246_822_519) >> 7) as u8 % n_parts as u8;
            speckled += 1;
        }
    }
    assert!(speckled > 2000, "the box covers {speckled} pixels only");

    let mut start = truth.clone();
    for (k, (_, i)) in arm_joints(&robot).iter().enumerate() {
        start.0[*i] += f64::to_radians(if k % 2 == 0 { 2.0 } else { -2.0 });
    }
    let sigma = vec![PRIOR_DEG.to_radians(); robot.actuated.len()];
    let est = no_estimates(&robot);
    let left: Vec<(String, usize)> = arm_joints(&robot)
        .into_iter()
        .filter(|(n, _)| n.starts_with("left"))
        .collect();
    // The largest left-arm error (degrees) over the joints that the image sees (sigma below the
    // prior's), over those it does not, and over all.
    let worst = |params: DenseParams| {
        let mut fit = DenseFit::new(&robot, params).unwrap();
        let out = fit_frame(
            &robot, &mut fit, &depth, &labels, &intr, &start, &start.0, &sigma, &est, None,
        );
        let (mut seen, mut unseen) = (Vec::new(), Vec::new());
        for (name, i) in &left {
            let err = (out.config.0[*i] - truth.0[*i]).to_degrees();
            let sigma = out.data_sigma[*i].to_degrees();
            eprintln!("  {name}: 2 deg off -> {err:+.3} deg (the image's sigma {sigma:.2} deg)");
            if sigma < PRIOR_DEG {
                seen.push(err.abs());
            } else {
                unseen.push(err.abs());
            }
        }
        let all = max_or_nan(seen.iter().chain(&unseen).copied());
        (max_or_nan(seen), max_or_nan(unseen), all, out.status)
    };
    let (seen, unseen, filtered, status) = worst(DenseParams::default());
    let (_, _, unfiltered, _) = worst(DenseParams {
        min_label_agreement: 0,
        ..DenseParams::default()
    });
    eprintln!(
        "{speckled} speckled pixels; worst left-arm error {filtered:.2} deg ({status:?}; the joints \
         that the image sees {seen:.2} deg, the others {unseen:.2} deg), without the filter \
         {unfiltered:.2} deg"
    );
    assert_eq!(status, DenseStatus::Accepted);
    // Reached: 0.27 deg (left J5) from the start's 2 degrees.
    assert!(
        within(seen, 0.5),
        "the arm moved: the left-arm joints that the image sees are up to {seen:.2} deg off"
    );
    // Reached: 2.05 deg (left J7, which the image does not see, held by the prior at its start).
    assert!(
        within(unseen, 2.5),
        "the left-arm joints that the image does not see are up to {unseen:.2} deg off"
    );
    assert!(
        unfiltered > filtered,
        "the filter made no difference ({unfiltered:.2} vs {filtered:.2} deg)"
    );
}

#[test]
fn a_label_agreement_beyond_the_8_neighbours_is_refused_by_name() {
    let robot = dual_wam();
    let params = DenseParams {
        min_label_agreement: 9,
        ..DenseParams::default()
    };
    match DenseFit::new(&robot, params) {
        Err(e) => assert!(e.to_string().contains("min_label_agreement"), "{e}"),
        Ok(_) => panic!("a label agreement of 9 of 8 neighbours was accepted"),
    }
}
