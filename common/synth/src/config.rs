//! Every parameter of synthetic data generation; recorded whole in the dataset's manifest.

use armpose_render::{Intrinsics, SensorModel};
use serde::{Deserialize, Serialize};

/// What surrounds the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Background {
    /// A room (floor, walls) with two chairs, a table, a closet and a shelf, placed at random.
    #[default]
    Room,
    /// The isolated robot: nothing else in view.
    None,
}

/// Where the camera is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum CameraSpec {
    /// The robot's own camera link; its joints (for example a pan-tilt head) cycle through the
    /// description's camera poses, with jitter.
    Link { link: String },
    /// A fixed camera: eye and target in the robot's base frame (z up).
    LookAt { eye: [f64; 3], target: [f64; 3] },
    /// Cameras around the robot looking at `target`: distance, azimuth and elevation drawn per pose.
    Orbit {
        target: [f64; 3],
        distance_m: [f64; 2],
        azimuth_deg: [f64; 2],
        elevation_deg: [f64; 2],
    },
}

/// Smooth, non-periodic joint motion: per joint a sum of sines with incommensurate frequencies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionConfig {
    /// Frequency range of the sines, Hz (at the frame rate's time base).
    pub frequency_hz: [f64; 2],
    /// Sines per joint.
    pub components: u32,
    /// Per-frame Gaussian perturbation, standard deviation as a fraction of the joint's range.
    pub perturbation: f64,
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig {
            frequency_hz: [0.03, 0.25],
            components: 3,
            perturbation: 0.02,
        }
    }
}

/// Simulated joint encoders: truth + constant per-sequence bias + per-frame noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EncoderConfig {
    /// Standard deviation of each joint's constant calibration bias, degrees.
    pub bias_sigma_deg: f64,
    /// Standard deviation of the per-frame reading noise, degrees.
    pub noise_sigma_deg: f64,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        EncoderConfig {
            bias_sigma_deg: 3.0,
            noise_sigma_deg: 0.1,
        }
    }
}

/// A constant calibration error of an external camera's recorded pose, as a hand-eye calibration
/// leaves it: the recorded pose is the true one moved by this much in a direction drawn from the
/// seed (translation and rotation axis each a random unit vector, in the camera frame). The
/// rendering and the truth keep the true pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct CameraPoseError {
    /// Length of the translation error, millimetres.
    pub translation_mm: f64,
    /// Angle of the rotation error, degrees.
    pub rotation_deg: f64,
}

impl CameraPoseError {
    /// Whether there is any error.
    pub fn is_zero(&self) -> bool {
        self.translation_mm == 0.0 && self.rotation_deg == 0.0
    }
}

/// Things between the camera and the robot that hide parts of it (labelled background).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct OccluderConfig {
    /// Boxes and cylinders per furniture layout, each on a line of sight from the camera to one
    /// of the robot's joints at the layout's first frame; they stand still while the arm moves.
    pub count: u32,
    /// A cylinder held in the hand after the description's first `wrist` joint, moving with it.
    pub held_object: bool,
}

/// The whole configuration of a synthetic dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthConfig {
    pub frames: u64,
    pub seed: u64,
    /// Frame rate of the sequence; the trajectory's time base.
    pub fps: f64,
    pub background: Background,
    pub intrinsics: Intrinsics,
    pub sensor: SensorModel,
    pub camera: CameraSpec,
    /// Frames per camera pose.
    pub camera_every: u64,
    /// Per-frame jitter of the camera pose (joint angles or view angles), degrees.
    pub camera_jitter_deg: f64,
    /// Frames per furniture layout.
    pub layout_every: u64,
    pub motion: MotionConfig,
    pub encoders: EncoderConfig,
    /// Occluders (none in datasets made before they existed).
    #[serde(default)]
    pub occluders: OccluderConfig,
    /// The constant error of an external camera's recorded pose (none in datasets made before it
    /// existed).
    #[serde(default)]
    pub camera_pose_error: CameraPoseError,
}

impl SynthConfig {
    /// Defaults for a robot: its camera link if it has one, else cameras orbiting it.
    pub fn defaults_for(robot: &armpose_robot::Robot) -> Self {
        let camera = match robot.camera_link {
            Some(l) => CameraSpec::Link {
                link: robot.links[l].name.clone(),
            },
            None => crate::camera::default_orbit(robot),
        };
        SynthConfig {
            frames: 100,
            seed: 1,
            fps: 30.0,
            background: Background::Room,
            intrinsics: Intrinsics::xtion(),
            sensor: SensorModel::kinect(),
            camera,
            camera_every: 25,
            camera_jitter_deg: 1.0,
            layout_every: 50,
            motion: MotionConfig::default(),
            encoders: EncoderConfig::default(),
            occluders: OccluderConfig::default(),
            camera_pose_error: CameraPoseError::default(),
        }
    }

    /// Checks the numbers before any work starts.
    pub fn validate(&self) -> Result<(), crate::SynthError> {
        let bad = |m: &str| Err(crate::SynthError::Config(m.to_string()));
        if self.frames == 0 {
            return bad("frames must be at least 1");
        }
        if !(self.fps > 0.0 && self.fps.is_finite()) {
            return bad("fps must be a positive number");
        }
        if self.camera_every == 0 || self.layout_every == 0 {
            return bad("camera_every and layout_every must be at least 1");
        }
        if self.intrinsics.width == 0
            || self.intrinsics.height == 0
            || self.intrinsics.fx.is_nan()
            || self.intrinsics.fx <= 0.0
            || self.intrinsics.fy.is_nan()
            || self.intrinsics.fy <= 0.0
        {
            return bad("camera intrinsics must have a positive size and focal length");
        }
        if let Some((near, far)) = self.sensor.range_m
            && !(near > 0.0 && far > near)
        {
            return bad("sensor range must satisfy 0 < near < far");
        }
        for (name, v) in [
            ("encoder bias sigma", self.encoders.bias_sigma_deg),
            ("encoder noise sigma", self.encoders.noise_sigma_deg),
            ("motion perturbation", self.motion.perturbation),
            ("camera jitter", self.camera_jitter_deg),
            ("disparity noise", self.sensor.disparity_noise_px),
            (
                "camera pose error (translation)",
                self.camera_pose_error.translation_mm,
            ),
            (
                "camera pose error (rotation)",
                self.camera_pose_error.rotation_deg,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(crate::SynthError::Config(format!(
                    "{name} must be a finite number >= 0, not {v}"
                )));
            }
        }
        let [f0, f1] = self.motion.frequency_hz;
        if !(f0 > 0.0 && f1 >= f0) || self.motion.components == 0 {
            return bad(
                "motion frequencies must satisfy 0 < low <= high, with at least one component",
            );
        }
        if let CameraSpec::Orbit { distance_m, .. } = &self.camera
            && !(distance_m[0] > 0.0 && distance_m[1] >= distance_m[0])
        {
            return bad("orbit distance must satisfy 0 < min <= max");
        }
        Ok(())
    }
}
