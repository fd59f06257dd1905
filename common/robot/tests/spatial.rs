//! Spatial helpers: URDF rpy order and the optical look-at frame.

use std::f64::consts::FRAC_PI_2;

use armpose_robot::spatial::{look_at, pose_from_xyz_rpy};
use nalgebra::{Point3, Vector3};

fn assert_vec(what: &str, got: Vector3<f64>, want: [f64; 3]) {
    let want = Vector3::from(want);
    assert!(
        (got - want).norm() < 1e-9,
        "{what}: got {got:?}, want {want:?}"
    );
}

#[test]
fn rpy_is_fixed_axis_roll_then_pitch_then_yaw() {
    // R = Rz(yaw) Ry(pitch) Rx(roll). With roll = yaw = 90 deg:
    //   y -> Rx(90) y = z -> Rz(90) z = z;   x -> Rx x = x -> Rz(90) x = y.
    // (The other order, Rx Rz, would send y -> Rz(90) y = -x -> Rx(90)(-x) = -x.)
    let t = pose_from_xyz_rpy([1.0, 2.0, 3.0], [FRAC_PI_2, 0.0, FRAC_PI_2]);
    assert_vec("y", t.rotation * Vector3::y(), [0.0, 0.0, 1.0]);
    assert_vec("x", t.rotation * Vector3::x(), [0.0, 1.0, 0.0]);
    assert_vec("translation", t.translation.vector, [1.0, 2.0, 3.0]);
    // Pitch 90 deg alone: Ry(90) x = (cos 90, 0, -sin 90) = (0, 0, -1).
    let t = pose_from_xyz_rpy([0.0; 3], [0.0, FRAC_PI_2, 0.0]);
    assert_vec("pitch x", t.rotation * Vector3::x(), [0.0, 0.0, -1.0]);
}

#[test]
fn look_at_gives_an_optical_frame() {
    // From (0, 0, 1) looking along +x with z up: forward z = +x, right x = forward x up
    // = (1, 0, 0) x (0, 0, 1) = (0, -1, 0), down y = z x x = (1, 0, 0) x (0, -1, 0) = (0, 0, -1).
    let eye = Point3::new(0.0, 0.0, 1.0);
    let t = look_at(eye, Point3::new(2.0, 0.0, 1.0), Vector3::z());
    let r = t.rotation.to_rotation_matrix();
    assert_vec("x right", r.matrix().column(0).into(), [0.0, -1.0, 0.0]);
    assert_vec("y down", r.matrix().column(1).into(), [0.0, 0.0, -1.0]);
    assert_vec("z forward", r.matrix().column(2).into(), [1.0, 0.0, 0.0]);
    assert_vec("eye", t.translation.vector, [0.0, 0.0, 1.0]);
    // The target is straight ahead at depth 2; a point above it has negative y (up in the image),
    // a point to the viewer's right (-y world when facing +x) has positive x.
    assert_vec(
        "target",
        (t.inverse() * Point3::new(2.0, 0.0, 1.0)).coords,
        [0.0, 0.0, 2.0],
    );
    assert_vec(
        "above",
        (t.inverse() * Point3::new(2.0, 0.0, 1.5)).coords,
        [0.0, -0.5, 2.0],
    );
    assert_vec(
        "right",
        (t.inverse() * Point3::new(2.0, -0.5, 1.0)).coords,
        [0.5, 0.0, 2.0],
    );

    // An oblique view: from (1, 1, 1) at the origin, z up. z = -(1, 1, 1)/sqrt 3;
    // x = z x up = -(1, 1, 1) x (0, 0, 1) / sqrt 3 = -(1, -1, 0)/sqrt 3, normalised (-1, 1, 0)/sqrt 2.
    let t = look_at(Point3::new(1.0, 1.0, 1.0), Point3::origin(), Vector3::z());
    let r = t.rotation.to_rotation_matrix();
    let s2 = 2f64.sqrt();
    let s3 = 3f64.sqrt();
    assert_vec(
        "oblique z",
        r.matrix().column(2).into(),
        [-1.0 / s3, -1.0 / s3, -1.0 / s3],
    );
    assert_vec(
        "oblique x",
        r.matrix().column(0).into(),
        [-1.0 / s2, 1.0 / s2, 0.0],
    );
    // y = z x x must point downwards (negative world z) and be a unit vector.
    let y: Vector3<f64> = r.matrix().column(1).into();
    assert!(y.z < 0.0 && (y.norm() - 1.0).abs() < 1e-9, "{y:?}");
    assert!((r.matrix().determinant() - 1.0).abs() < 1e-9);
}

#[test]
fn look_at_along_up_still_gives_a_rotation() {
    // Looking straight down with z up: x = z x up is zero; any perpendicular will do.
    let t = look_at(Point3::new(0.0, 0.0, 2.0), Point3::origin(), Vector3::z());
    let r = t.rotation.to_rotation_matrix();
    assert_vec("z", r.matrix().column(2).into(), [0.0, 0.0, -1.0]);
    let m = r.matrix();
    assert!((m.transpose() * m - nalgebra::Matrix3::identity()).norm() < 1e-9);
    assert!((m.determinant() - 1.0).abs() < 1e-9);
    assert_vec(
        "target",
        (t.inverse() * Point3::origin()).coords,
        [0.0, 0.0, 2.0],
    );
}
