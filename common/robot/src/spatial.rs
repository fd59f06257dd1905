//! Small spatial helpers shared by the model and its users.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// A pose from URDF `xyz` and `rpy` (fixed-axis roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll)).
pub fn pose_from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// A pose from the 7 numbers that messages and datasets carry it as: translation x, y, z, then
/// the rotation's unit quaternion x, y, z, w.
pub fn pose_from_array(a: &[f64; 7]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(a[0], a[1], a[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(a[6], a[3], a[4], a[5])),
    )
}

/// A pose as the 7 numbers of [`pose_from_array`].
pub fn pose_to_array(p: &Isometry3<f64>) -> [f64; 7] {
    let (t, r) = (p.translation.vector, p.rotation.coords);
    [t.x, t.y, t.z, r.x, r.y, r.z, r.w]
}

/// The pose of an optical camera (x right, y down, z forward) at `eye` looking at `target`,
/// with `up` the world direction that should appear upwards in the image.
pub fn look_at(eye: Point3<f64>, target: Point3<f64>, up: Vector3<f64>) -> Isometry3<f64> {
    let z = (target - eye).normalize();
    let mut x = z.cross(&up);
    if x.norm() < 1e-9 {
        // Looking along `up`: any perpendicular will do.
        x = z.cross(&Vector3::x());
        if x.norm() < 1e-9 {
            x = z.cross(&Vector3::y());
        }
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let rot = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
    Isometry3::from_parts(
        eye.coords.into(),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}
