//! One synthetic frame from the configuration and its index.

use armpose_render::camera_model::DepthCamera;
use armpose_render::{DepthImage, RenderScene};
use armpose_robot::{Forward, JointConfig, Robot, Visual};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rand::Rng;

use crate::camera::CameraRig;
use crate::config::{Background, CameraPoseError, SynthConfig};
use crate::encoders::Encoders;
use crate::error::SynthError;
use crate::motion::Trajectory;
use crate::occluders::{HeldObject, sample_occluders};
use crate::rng::{Stream, rng, sensor_seed};

/// A rendered frame with everything known about it.
#[derive(Debug, Clone)]
pub struct SynthFrame {
    pub seq: u64,
    pub timestamp_s: f64,
    /// Depth (after the sensor model) and part labels.
    pub image: DepthImage,
    /// The true configuration.
    pub truth: JointConfig,
    /// The simulated encoder readings.
    pub encoders: JointConfig,
    /// The optical frame's pose in the robot's base frame.
    pub camera_pose: Isometry3<f64>,
    /// The camera pose as recorded: the true one with the configured calibration error.
    pub recorded_camera_pose: Isometry3<f64>,
    /// True when the camera does not ride on the robot (its pose is known without the encoders).
    pub external_camera: bool,
    /// Per estimated joint: its axis point in the camera frame.
    pub joint_positions: Vec<[f64; 3]>,
    /// Per estimated joint: pixels of its part in the label image.
    pub visible_pixels: Vec<u32>,
}

/// Makes the frames of one synthetic sequence.
pub struct Generator<'a> {
    robot: &'a Robot,
    cfg: SynthConfig,
    robot_scene: RenderScene,
    camera: DepthCamera,
    rig: CameraRig,
    trajectory: Trajectory,
    encoders: Encoders,
    keep_out: f64,
    held: Option<HeldObject>,
    /// The recorded camera pose's error, in the camera frame (`recorded = true * error`).
    camera_error: Isometry3<f64>,
}

impl<'a> Generator<'a> {
    /// Prepares the robot's geometry, the camera, the trajectory and the encoders of the sequence.
    pub fn new(robot: &'a Robot, cfg: SynthConfig) -> Result<Self, SynthError> {
        cfg.validate()?;
        let rig = CameraRig::new(
            robot,
            &cfg.camera,
            cfg.camera_every,
            cfg.camera_jitter_deg,
            cfg.seed,
        )?;
        let trajectory = Trajectory::new(robot, &cfg.motion, cfg.seed, rig.held_joints());
        let encoders = Encoders::new(robot, &cfg.encoders, cfg.seed);
        let keep_out = (reach(robot, &trajectory) + 0.25).max(camera_clearance(&cfg.camera));
        let held = cfg
            .occluders
            .held_object
            .then(|| HeldObject::new(robot))
            .transpose()?;
        let e = cfg.camera_pose_error;
        if !e.is_zero() && rig.on_robot() {
            return Err(SynthError::Config(format!(
                "a camera pose error applies to an external camera, and robot '{}' carries this one (its pose follows from the encoders)",
                robot.name
            )));
        }
        let camera_error = sample_camera_error(&e, cfg.seed);
        Ok(Generator {
            robot,
            robot_scene: RenderScene::robot(robot),
            camera: DepthCamera::new(cfg.intrinsics, cfg.sensor.clone()),
            rig,
            trajectory,
            encoders,
            keep_out,
            held,
            camera_error,
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SynthConfig {
        &self.cfg
    }

    /// The static scene of frame `i` (the room of its layout, or nothing).
    pub fn scene_shapes(&self, i: u64) -> Vec<Visual> {
        match self.cfg.background {
            Background::Room => crate::room::sample_room(
                &mut rng(self.cfg.seed, Stream::Layout, i / self.cfg.layout_every),
                self.keep_out,
            ),
            Background::None => Vec::new(),
        }
    }

    /// The true configuration, its forward kinematics and the camera pose of frame `i`.
    fn state(&self, i: u64) -> Result<(JointConfig, Forward, Isometry3<f64>), SynthError> {
        let robot = self.robot;
        let t = i as f64 / self.cfg.fps;
        let mut base = JointConfig::mid_range(robot);
        self.rig.set_joints(robot, i, &mut base);
        let truth = self.trajectory.at(i, t, &base);
        let fk = robot.forward(&truth)?;
        let camera_pose = self.rig.pose(i, &fk);
        Ok((truth, fk, camera_pose))
    }

    /// The occluders of frame `i`: those of its layout, placed at the layout's first frame, and
    /// the held object at the hand's pose in `fk`.
    fn occluder_shapes(&self, i: u64, fk: &Forward) -> Result<Vec<Visual>, SynthError> {
        let mut shapes = Vec::new();
        let count = self.cfg.occluders.count;
        if count > 0 {
            let layout = i / self.cfg.layout_every;
            let (_, fk0, camera0) = self.state(layout * self.cfg.layout_every)?;
            shapes = sample_occluders(
                &mut rng(self.cfg.seed, Stream::Occluders, layout),
                count,
                self.robot,
                &fk0,
                &camera0,
                &self.cfg.intrinsics,
            );
        }
        if let Some(h) = &self.held {
            shapes.push(h.shape(fk));
        }
        Ok(shapes)
    }

    /// Renders frame `i`. A pure function of the configuration and `i`.
    pub fn frame(&self, i: u64) -> Result<SynthFrame, SynthError> {
        let robot = self.robot;
        let t = i as f64 / self.cfg.fps;
        let (truth, fk, camera_pose) = self.state(i)?;

        let mut shapes = self.scene_shapes(i);
        shapes.extend(self.occluder_shapes(i, &fk)?);
        let mut poses = self.robot_scene.world_poses(&fk);
        poses.extend(shapes.iter().map(|v| v.origin));
        let scene = self.robot_scene.clone().with_static(&shapes);
        let image =
            self.camera
                .capture(&scene, &poses, &camera_pose, sensor_seed(self.cfg.seed), i);

        let cam_inv = camera_pose.inverse();
        let parts = &robot.parts;
        let mut part_pixels = vec![0u32; parts.parts.len()];
        for &l in &image.labels {
            if l >= armpose_robot::label::FIRST_PART
                && let Some(c) =
                    part_pixels.get_mut((l - armpose_robot::label::FIRST_PART) as usize)
            {
                *c += 1;
            }
        }
        let mut joint_positions = Vec::with_capacity(parts.estimated.len());
        let mut visible_pixels = Vec::with_capacity(parts.estimated.len());
        for &j in &parts.estimated {
            let p: Point3<f64> = cam_inv * fk.joint_point(j);
            joint_positions.push([p.x, p.y, p.z]);
            visible_pixels.push(parts.joint_part[j].map(|p| part_pixels[p]).unwrap_or(0));
        }
        Ok(SynthFrame {
            seq: i,
            timestamp_s: t,
            image,
            encoders: self.encoders.read(robot, i, &truth),
            truth,
            camera_pose,
            recorded_camera_pose: camera_pose * self.camera_error,
            external_camera: !self.rig.on_robot(),
            joint_positions,
            visible_pixels,
        })
    }
}

/// The calibration error: a translation of the configured length and a rotation of the
/// configured angle, each along a random unit vector drawn from the seed.
fn sample_camera_error(e: &CameraPoseError, seed: u64) -> Isometry3<f64> {
    let mut r = rng(seed, Stream::CameraPoseError, 0);
    let mut unit = || loop {
        let v = Vector3::<f64>::new(
            r.random_range(-1.0..1.0),
            r.random_range(-1.0..1.0),
            r.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if (0.1..=1.0).contains(&n) {
            return v / n;
        }
    };
    let t: Vector3<f64> = unit() * e.translation_mm * 1e-3;
    let axis = unit() * e.rotation_deg.to_radians();
    Isometry3::from_parts(t.into(), UnitQuaternion::from_scaled_axis(axis))
}

/// How far the moving robot reaches horizontally from its base: the largest distance of any link
/// origin from the z axis over samples of the trajectory.
fn reach(robot: &Robot, trajectory: &Trajectory) -> f64 {
    let base = JointConfig::mid_range(robot);
    let mut r: f64 = 0.3;
    for k in 0..64 {
        let q = trajectory.smooth_at(k as f64 * 7.3, &base);
        if let Ok(fk) = robot.forward(&q) {
            for l in &fk.links {
                r = r.max(l.translation.x.hypot(l.translation.y));
            }
        }
    }
    r
}

/// How far from the robot's base the furniture must stay so that an external camera is never inside
/// a piece of furniture or behind one: beyond the farthest camera position, plus a margin.
fn camera_clearance(spec: &crate::config::CameraSpec) -> f64 {
    use crate::config::CameraSpec;
    match spec {
        CameraSpec::Link { .. } => 0.0,
        CameraSpec::LookAt { eye, .. } => eye[0].hypot(eye[1]) + 0.5,
        CameraSpec::Orbit {
            target,
            distance_m,
            elevation_deg,
            ..
        } => {
            let horizontal = distance_m[1]
                * elevation_deg[0]
                    .to_radians()
                    .cos()
                    .abs()
                    .max(elevation_deg[1].to_radians().cos().abs());
            target[0].hypot(target[1]) + horizontal + 0.5
        }
    }
}
