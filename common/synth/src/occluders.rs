//! Things that hide parts of the robot from the camera: boxes and cylinders standing on lines of
//! sight from the camera to the robot's joints, and an object held in a hand. All are labelled
//! background, as an unknown object is to the classifier.

use armpose_robot::spatial::pose_from_xyz_rpy;
use armpose_robot::{Forward, JointId, LinkId, Robot, Shape, Visual};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;

use crate::SynthError;

/// The held object: the hand link it moves with, and the links beyond it (fingers) whose mean
/// position is where it sits.
pub(crate) struct HeldObject {
    wrist: JointId,
    hand: LinkId,
    beyond: Vec<LinkId>,
}

impl HeldObject {
    /// The object for the hand after the description's first `wrist` joint.
    pub(crate) fn new(robot: &Robot) -> Result<HeldObject, SynthError> {
        let wrist = robot
            .parts
            .roles
            .get("wrist")
            .and_then(|js| js.first().copied())
            .ok_or_else(|| {
                SynthError::Config(format!(
                    "a held object goes into the hand after the description's first `wrist` joint, and robot '{}' has no `wrist` role",
                    robot.name
                ))
            })?;
        let hand = robot.joints[wrist].child;
        let mut beyond = vec![hand];
        // Joints are stored parent before child: one pass collects the subtree.
        for j in &robot.joints {
            if beyond.contains(&j.parent) {
                beyond.push(j.child);
            }
        }
        Ok(HeldObject {
            wrist,
            hand,
            beyond,
        })
    }

    /// The object at the hand's pose in `fk`: a cylinder (radius 3.5 cm, 18 cm long) across the
    /// hand, 5 cm beyond the middle of the hand's links.
    pub(crate) fn shape(&self, fk: &Forward) -> Visual {
        let n = self.beyond.len() as f64;
        let mid = self
            .beyond
            .iter()
            .fold(Vector3::zeros(), |a, &l| a + fk.links[l].translation.vector)
            / n;
        let out = mid - fk.joint_point(self.wrist).coords;
        let centre = mid + out.try_normalize(1e-9).unwrap_or_else(Vector3::z) * 0.05;
        // The cylinder's axis (z) along the hand link's x axis: across the hand.
        let rotation = fk.links[self.hand].rotation
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        Visual {
            origin: Isometry3::from_parts(Translation3::from(centre), rotation),
            shape: Shape::Cylinder {
                radius: 0.035,
                length: 0.18,
            },
        }
    }
}

/// `count` boxes and cylinders, each on the line of sight from `camera` (optical frame in the
/// base frame) to one of the robot's estimated joints in view (any estimated joint when none is),
/// 45-75 % of the way from the camera, sized 6-25 cm and turned at random.
pub(crate) fn sample_occluders(
    rng: &mut impl Rng,
    count: u32,
    robot: &Robot,
    fk: &Forward,
    camera: &Isometry3<f64>,
    intrinsics: &armpose_dataset::Intrinsics,
) -> Vec<Visual> {
    let estimated = &robot.parts.estimated;
    let cam_inv = camera.inverse();
    let in_view: Vec<Point3<f64>> = estimated
        .iter()
        .map(|&j| fk.joint_point(j))
        .filter(|p| {
            let c = cam_inv * p;
            c.z > 0.1 && intrinsics.in_view([c.x, c.y, c.z])
        })
        .collect();
    let targets: Vec<Point3<f64>> = if in_view.is_empty() {
        estimated.iter().map(|&j| fk.joint_point(j)).collect()
    } else {
        in_view
    };
    let eye = Point3::from(camera.translation.vector);
    let mut out = Vec::with_capacity(count as usize);
    for _ in 0..count {
        let Some(&target) = targets.get(rng.random_range(0..targets.len().max(1))) else {
            break;
        };
        let s = rng.random_range(0.45..0.75);
        let centre = eye + (target - eye) * s;
        let rpy = [
            rng.random_range(-3.2..3.2),
            rng.random_range(-1.5..1.5),
            rng.random_range(-3.2..3.2),
        ];
        let shape = if rng.random_bool(0.5) {
            Shape::Box {
                size: [
                    rng.random_range(0.06..0.25),
                    rng.random_range(0.06..0.25),
                    rng.random_range(0.06..0.25),
                ],
            }
        } else {
            Shape::Cylinder {
                radius: rng.random_range(0.03..0.07),
                length: rng.random_range(0.15..0.4),
            }
        };
        out.push(Visual {
            origin: pose_from_xyz_rpy([centre.x, centre.y, centre.z], rpy),
            shape,
        });
    }
    out
}
