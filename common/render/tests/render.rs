//! The rasteriser against analytic depth, against the parry reference ray caster, and the sensor model.

use armpose_render::camera_model::DepthCamera;
use armpose_render::raycast::{RayBody, render_reference, robot_bodies};
use armpose_render::{DepthImage, Intrinsics, Rasterizer, RenderScene, SensorModel};
use armpose_robot::spatial::{look_at, pose_from_xyz_rpy};
use armpose_robot::{JointConfig, Robot, Shape, Visual, label};
use nalgebra::{Isometry3, Point3, Vector3};

/// A one-link robot with a box and a cylinder, written to a temporary URDF.
fn box_and_cylinder_robot() -> (tempfile::TempDir, Robot) {
    let dir = tempfile::tempdir().unwrap();
    let urdf = r#"<?xml version="1.0"?>
<robot name="shapes">
  <link name="base"/>
  <link name="body">
    <visual><origin xyz="0 0 1.5" rpy="0 0 0"/><geometry><box size="0.4 0.4 0.2"/></geometry></visual>
    <visual><origin xyz="0.5 0 2.0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.1" length="0.6"/></geometry></visual>
  </link>
  <joint name="slide" type="prismatic">
    <parent link="base"/><child link="body"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
</robot>"#;
    let path = dir.path().join("shapes.urdf");
    std::fs::write(&path, urdf).unwrap();
    let robot = Robot::load(&path).unwrap();
    (dir, robot)
}

/// Depth of the first hit of the pixel ray (u, v) with the box front face or the cylinder, if any.
/// The camera frame is the root frame (identity pose): x right, y down, z forward.
fn analytic_depth(intr: &Intrinsics, u: u32, v: u32) -> Option<f64> {
    let tx = (u as f64 - intr.cx) / intr.fx;
    let ty = (v as f64 - intr.cy) / intr.fy;
    let mut best: Option<f64> = None;
    // Box: front face z = 1.4, |x| <= 0.2, |y| <= 0.2 (its sides face away from the camera).
    let z = 1.4;
    if (tx * z).abs() <= 0.2 && (ty * z).abs() <= 0.2 {
        best = Some(z);
    }
    // Cylinder: axis along y through (0.5, ., 2.0), radius 0.1, |y| <= 0.3.
    // (t z - 0.5)^2 + (z - 2)^2 = 0.01  ->  (t^2 + 1) z^2 - (t + 4) z + 4.24 = 0
    let (a, b, c) = (tx * tx + 1.0, -(tx + 4.0), 0.25 + 4.0 - 0.01);
    let disc = b * b - 4.0 * a * c;
    if disc >= 0.0 {
        let z = (-b - disc.sqrt()) / (2.0 * a);
        if (ty * z).abs() <= 0.3 && best.is_none_or(|d| z < d) {
            best = Some(z);
        }
    }
    best
}

#[test]
fn box_and_cylinder_render_their_analytic_depth_and_exact_labels() {
    let (_dir, robot) = box_and_cylinder_robot();
    let intr = Intrinsics::xtion();
    let scene = RenderScene::robot(&robot);
    let fk = robot.forward(&JointConfig::zeros(&robot)).unwrap();
    let img = Rasterizer::new(intr).render(&scene, &scene.world_poses(&fk), &Isometry3::identity());
    let part_label = robot.parts.link_label(robot.link("body").unwrap());
    assert!(part_label >= label::FIRST_PART);

    let truth: Vec<Option<f64>> = (0..intr.height)
        .flat_map(|v| (0..intr.width).map(move |u| (u, v)))
        .map(|(u, v)| analytic_depth(&intr, u, v))
        .collect();
    let hit = |u: i64, v: i64| -> bool {
        u >= 0
            && v >= 0
            && u < intr.width as i64
            && v < intr.height as i64
            && truth[(v * intr.width as i64 + u) as usize].is_some()
    };
    let (mut compared, mut worst, mut boundary_mismatch) = (0, 0f64, 0);
    for v in 0..intr.height as i64 {
        for u in 0..intr.width as i64 {
            let i = (v * intr.width as i64 + u) as usize;
            let rendered = img.depth[i] > 0.0;
            // The label image marks exactly the robot's pixels.
            assert_eq!(
                img.labels[i] == part_label,
                rendered,
                "label and depth disagree at ({u}, {v})"
            );
            let on_boundary =
                (-1..=1).any(|dv| (-1..=1).any(|du| hit(u + du, v + dv) != hit(u, v)));
            match (truth[i], rendered) {
                (Some(z), true) => {
                    compared += 1;
                    worst = worst.max((img.depth[i] as f64 - z).abs());
                }
                (None, false) => {}
                _ => {
                    assert!(
                        on_boundary,
                        "pixel ({u}, {v}) is {} but the analytic silhouette says otherwise",
                        if rendered { "hit" } else { "empty" }
                    );
                    boundary_mismatch += 1;
                }
            }
        }
    }
    assert!(compared > 20_000, "only {compared} pixels compared");
    assert!(worst < 1e-3, "worst depth error {worst} m");
    assert!(
        boundary_mismatch < compared / 100,
        "{boundary_mismatch} silhouette pixels differ"
    );
}

fn panda() -> Robot {
    let path = std::path::Path::new(armpose_models::PANDA_URDF);
    assert!(
        path.is_file(),
        "the third-party Panda is expected at {} (models/franka_panda)",
        path.display()
    );
    Robot::load(path).unwrap()
}

#[test]
fn panda_rasterised_matches_the_parry_reference_ray_caster() {
    let robot = panda();
    let intr = Intrinsics::xtion_scaled(160, 120);
    let mut q = JointConfig::mid_range(&robot);
    q.0[3] = -1.6; // bend the elbow
    let fk = robot.forward(&q).unwrap();
    let camera = look_at(
        Point3::new(1.4, 0.6, 0.9),
        Point3::new(0.0, 0.0, 0.45),
        Vector3::z(),
    );

    let scene = RenderScene::robot(&robot);
    let raster = Rasterizer::new(intr).render(&scene, &scene.world_poses(&fk), &camera);
    let ray_bodies = robot_bodies(&robot);
    let placed: Vec<(&RayBody, Isometry3<f64>)> = ray_bodies
        .iter()
        .map(|(l, local, b)| (b, fk.links[*l] * local))
        .collect();
    let reference = render_reference(&placed, &camera, &intr);

    let robot_px = reference.depth.iter().filter(|&&z| z > 0.0).count();
    assert!(robot_px > 1500, "the Panda covers only {robot_px} pixels");
    let (mut both, mut close, mut label_same, mut mask_diff) = (0, 0, 0, 0);
    for i in 0..(intr.pixel_count() as usize) {
        let (a, b) = (raster.depth[i], reference.depth[i]);
        if (a > 0.0) != (b > 0.0) {
            mask_diff += 1;
        }
        if a > 0.0 && b > 0.0 {
            both += 1;
            if (a - b).abs() < 2e-3 {
                close += 1;
            }
            if raster.labels[i] == reference.labels[i] {
                label_same += 1;
            }
        }
    }
    assert!(
        mask_diff * 50 < robot_px,
        "{mask_diff} of {robot_px} silhouette pixels differ"
    );
    assert!(
        close * 100 >= both * 99,
        "{close} of {both} depths within 2 mm"
    );
    assert!(
        label_same * 100 >= both * 99,
        "{label_same} of {both} labels agree"
    );
}

/// A static scene of one shape in front of an identity camera.
fn static_scene(shapes: Vec<Visual>) -> RenderScene {
    RenderScene::default().with_static(&shapes)
}

fn wall(z: f64) -> Visual {
    Visual {
        origin: pose_from_xyz_rpy([0.0, 0.0, z + 0.05], [0.0; 3]),
        shape: Shape::Box {
            size: [20.0, 20.0, 0.1],
        },
    }
}

#[test]
fn quantised_depth_steps_grow_with_z_squared() {
    // A floor-like plane tilted away from the camera: normal (0, sin t, cos t) with t = 1.243,
    // through (0, 0.09, 1.5), so z = 0.5686 / (0.9467 y/z + 0.3222): 0.8 m at the bottom row, 2.5 m at v = 182.
    let plane = Visual {
        origin: pose_from_xyz_rpy([0.0, 0.09, 1.5], [-1.243, 0.0, 0.0]),
        shape: Shape::Box {
            size: [8.0, 8.0, 0.01],
        },
    };
    let scene = static_scene(vec![plane]);
    let intr = Intrinsics::xtion();
    let mut sensor = SensorModel::ideal();
    sensor.quantization_px = Some(0.125);
    let cam = DepthCamera::new(intr, sensor.clone());
    let img = cam.capture(
        &scene,
        &scene.static_poses().unwrap(),
        &Isometry3::identity(),
        1,
        0,
    );
    let mut values: Vec<f32> = img.depth.iter().copied().filter(|&z| z > 0.0).collect();
    values.sort_by(f32::total_cmp);
    values.dedup();
    let fb = intr.fx * sensor.baseline_m;
    for z0 in [1.0f64, 2.0] {
        // Mean gap between consecutive distinct depths near z0.
        let near: Vec<f64> = values
            .iter()
            .map(|&z| z as f64)
            .filter(|z| (z - z0).abs() < 0.05 * z0)
            .collect();
        assert!(
            near.len() > 5,
            "too few depth levels near {z0} m: {}",
            near.len()
        );
        let step = (near[near.len() - 1] - near[0]) / (near.len() - 1) as f64;
        let predicted = z0 * z0 * 0.125 / fb;
        assert!(
            (step / predicted - 1.0).abs() < 0.1,
            "step at {z0} m is {step}, 1/8 px predicts {predicted}"
        );
    }
}

#[test]
fn projector_shadows_fall_on_the_baseline_side() {
    // A box at 1 m in front of a wall at 2 m; the projector sits at +x (right) of the camera,
    // so the shadow on the wall shows on the box's left (-u) side only.
    let block = Visual {
        origin: pose_from_xyz_rpy([0.0, 0.0, 1.05], [0.0; 3]),
        shape: Shape::Box {
            size: [0.3, 0.3, 0.1],
        },
    };
    let scene = static_scene(vec![block, wall(2.0)]);
    let intr = Intrinsics::xtion();
    let mut sensor = SensorModel::ideal();
    sensor.shadows = true;
    let img = DepthCamera::new(intr, sensor.clone()).capture(
        &scene,
        &scene.static_poses().unwrap(),
        &Isometry3::identity(),
        1,
        0,
    );
    let row = intr.cy as u32;
    // Box edges in the image: u = cx +- f * 0.15 / 1.0 = 320 +- 87.
    let (left_edge, right_edge) = (320 - 87, 320 + 87);
    let invalid = |range: std::ops::Range<u32>| range.filter(|&u| img.at(u, row) == 0.0).count();
    // Shadow width on the wall: f b (1/z_box - 1/z_wall) = 580 * 0.075 * 0.5 = 21.75 px.
    let left = invalid(left_edge - 40..left_edge);
    let right = invalid(right_edge + 1..right_edge + 41);
    assert!(
        (18..=25).contains(&left),
        "{left} shadowed pixels left of the box, expected about 22"
    );
    assert_eq!(right, 0, "no shadow expected right of the box");
    assert_eq!(img.label_at(left_edge - 5, row), label::NO_RETURN);
    assert!(img.at(intr.cx as u32, row) > 0.0, "the box itself is lit");
}

#[test]
fn ideal_sensor_returns_the_exact_rendered_depth() {
    let (_dir, robot) = box_and_cylinder_robot();
    let intr = Intrinsics::xtion();
    let scene = RenderScene::robot(&robot).with_static(&[wall(3.0)]);
    let fk = robot.forward(&JointConfig::zeros(&robot)).unwrap();
    let poses = scene.world_poses(&fk);
    let exact = Rasterizer::new(intr).render(&scene, &poses, &Isometry3::identity());
    let ideal = DepthCamera::new(intr, SensorModel::ideal()).capture(
        &scene,
        &poses,
        &Isometry3::identity(),
        7,
        3,
    );
    assert_eq!(exact, ideal);
    assert!(
        exact.depth.iter().all(|&z| z > 0.0),
        "the wall fills the view"
    );
}

#[test]
fn kinect_model_is_deterministic_across_thread_counts_and_seeds_matter() {
    let (_dir, robot) = box_and_cylinder_robot();
    let intr = Intrinsics::xtion();
    let scene = RenderScene::robot(&robot).with_static(&[wall(2.8)]);
    let fk = robot.forward(&JointConfig::zeros(&robot)).unwrap();
    let poses = scene.world_poses(&fk);
    let cam = DepthCamera::new(intr, SensorModel::kinect());
    let run = |threads: usize, seed: u64| -> DepthImage {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| cam.capture(&scene, &poses, &Isometry3::identity(), seed, 5))
    };
    let one = run(1, 42);
    assert_eq!(one, run(2, 42));
    assert_ne!(one.depth, run(2, 43).depth);
    // The model keeps most of the scene and marks what it drops as no return.
    let valid = one.depth.iter().filter(|&&z| z > 0.0).count();
    assert!(
        valid > (intr.pixel_count() as usize) * 8 / 10,
        "only {valid} valid pixels"
    );
    assert!(
        one.depth
            .iter()
            .zip(&one.labels)
            .all(|(&z, &l)| (z == 0.0) == (l == label::NO_RETURN))
    );
    // Noise is small: the wall stays within 3 cm of 2.8 m in the image centre.
    let z = one.at(100, 400);
    assert!((z - 2.8).abs() < 0.03, "wall at {z}");
}
