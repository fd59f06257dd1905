//! The room around the robot: floor, walls and furniture (two chairs, a table, a closet, a shelf),
//! each piece placed with a random 2D translation and a rotation about the floor normal.

use armpose_robot::spatial::pose_from_xyz_rpy;
use armpose_robot::{Shape, Visual};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;

/// A piece of furniture: boxes in its own frame (origin on the floor, z up) and its footprint radius.
struct Piece {
    name: &'static str,
    boxes: Vec<([f64; 3], [f64; 3])>, // (centre, size)
    radius: f64,
}

fn chair() -> Piece {
    let mut boxes = vec![
        ([0.0, 0.0, 0.45], [0.45, 0.45, 0.05]),
        ([-0.2, 0.0, 0.72], [0.05, 0.45, 0.5]),
    ];
    for (x, y) in [(0.19, 0.19), (0.19, -0.19), (-0.19, 0.19), (-0.19, -0.19)] {
        boxes.push(([x, y, 0.215], [0.04, 0.04, 0.43]));
    }
    Piece {
        name: "chair",
        boxes,
        radius: 0.35,
    }
}

fn table() -> Piece {
    let mut boxes = vec![([0.0, 0.0, 0.74], [1.2, 0.8, 0.04])];
    for (x, y) in [(0.54, 0.34), (0.54, -0.34), (-0.54, 0.34), (-0.54, -0.34)] {
        boxes.push(([x, y, 0.36], [0.06, 0.06, 0.72]));
    }
    Piece {
        name: "table",
        boxes,
        radius: 0.72,
    }
}

fn closet() -> Piece {
    Piece {
        name: "closet",
        boxes: vec![([0.0, 0.0, 1.0], [0.6, 1.0, 2.0])],
        radius: 0.6,
    }
}

fn shelf() -> Piece {
    let mut boxes = vec![
        ([0.0, 0.45, 0.9], [0.35, 0.02, 1.8]),
        ([0.0, -0.45, 0.9], [0.35, 0.02, 1.8]),
        ([-0.17, 0.0, 0.9], [0.01, 0.9, 1.8]),
    ];
    for k in 0..5 {
        boxes.push(([0.0, 0.0, 0.05 + 0.42 * k as f64], [0.35, 0.88, 0.02]));
    }
    Piece {
        name: "shelf",
        boxes,
        radius: 0.5,
    }
}

/// The room's static shapes in the robot's base frame (robot at the origin on the floor, z up).
/// `keep_out` is the radius around the robot that furniture must not enter (the robot's reach, and
/// any external camera with its line of sight); walls stand beyond it.
pub fn sample_room(rng: &mut impl Rng, keep_out: f64) -> Vec<Visual> {
    let mut shapes = Vec::new();
    let bx = |c: [f64; 3], s: [f64; 3]| Visual {
        origin: pose_from_xyz_rpy(c, [0.0; 3]),
        shape: Shape::Box { size: s },
    };
    // Floor, top face at z = 0.
    shapes.push(bx([0.0, 0.0, -0.05], [16.0, 16.0, 0.1]));
    // Four walls at random distances, beyond the keep-out radius.
    let beyond = |d: f64| d.max(keep_out + 0.8);
    let (front, back) = (
        beyond(rng.random_range(2.6..4.5)),
        beyond(rng.random_range(1.5..3.0)),
    );
    let (left, right) = (
        beyond(rng.random_range(2.0..4.0)),
        beyond(rng.random_range(2.0..4.0)),
    );
    let height = 2.8;
    shapes.push(bx([front + 0.05, 0.0, height / 2.0], [0.1, 16.0, height]));
    shapes.push(bx([-back - 0.05, 0.0, height / 2.0], [0.1, 16.0, height]));
    shapes.push(bx([0.0, left + 0.05, height / 2.0], [16.0, 0.1, height]));
    shapes.push(bx([0.0, -right - 0.05, height / 2.0], [16.0, 0.1, height]));

    let mut placed: Vec<(f64, f64, f64)> = Vec::new(); // x, y, radius
    for piece in [chair(), chair(), table(), closet(), shelf()] {
        let mut pose = (0.0, 0.0, 0.0);
        for attempt in 0..200 {
            let x = rng.random_range(-back + piece.radius..front - piece.radius);
            let y = rng.random_range(-right + piece.radius..left - piece.radius);
            let yaw = rng.random_range(0.0..std::f64::consts::TAU);
            pose = (x, y, yaw);
            let clear_robot = (x * x + y * y).sqrt() > keep_out + piece.radius;
            let clear_others = placed.iter().all(|&(px, py, pr)| {
                ((x - px).powi(2) + (y - py).powi(2)).sqrt() > pr + piece.radius
            });
            if clear_robot && clear_others {
                break;
            }
            if attempt == 199 {
                tracing::debug!(
                    "room: no free spot for the {} after 200 draws; placing it anyway",
                    piece.name
                );
            }
        }
        placed.push((pose.0, pose.1, piece.radius));
        let frame = Isometry3::from_parts(
            Translation3::new(pose.0, pose.1, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pose.2),
        );
        for (c, s) in &piece.boxes {
            shapes.push(Visual {
                origin: frame * pose_from_xyz_rpy(*c, [0.0; 3]),
                shape: Shape::Box { size: *s },
            });
        }
    }
    shapes
}
