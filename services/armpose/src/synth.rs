//! `armpose synth`: render a synthetic dataset.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use armpose_render::{Intrinsics, SensorModel};
use armpose_synth::{Background, CameraSpec, SynthConfig};
use clap::{Args, ValueEnum};

#[derive(Clone, Copy, ValueEnum)]
enum SensorArg {
    /// The structured-light (Kinect / Xtion) model.
    Kinect,
    /// Exact depth, no effects.
    Ideal,
}

/// Arguments of `armpose synth`.
#[derive(Args)]
pub struct SynthArgs {
    /// Robot: a .urdf, an armpose.toml description, or a directory with either (default: the
    /// project's dual-arm robot).
    #[arg(long)]
    robot: Option<PathBuf>,
    /// Number of frames.
    #[arg(long, default_value_t = 100)]
    frames: u64,
    /// Output dataset directory.
    #[arg(long)]
    out: PathBuf,
    /// Seed: the same seed gives the same files.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// What surrounds the robot [default: room].
    #[arg(long, value_enum)]
    background: Option<Background>,
    /// Sensor model [default: kinect].
    #[arg(long, value_enum)]
    sensor: Option<SensorArg>,
    /// Frame rate of the sequence (the motion's time base): lower it for more varied poses per
    /// frame. At 10 Hz and more the frames form a sequence that moves smoothly, as a real arm
    /// does: the per-frame joint perturbation and camera jitter are off unless --perturb-pct.
    #[arg(long, value_parser = armpose_stage::values::positive)]
    fps: Option<f64>,
    /// Per-frame Gaussian perturbation of the joints, percent of each joint's range, and the
    /// camera's per-frame jitter with it (1 degree per 2 percent) [default: 2 below 10 Hz, 0 from
    /// 10 Hz on].
    #[arg(long, value_parser = armpose_stage::values::within(0.0, 50.0))]
    perturb_pct: Option<f64>,
    /// Image width and height in pixels (focal length scales with the width).
    #[arg(long, num_args = 2, value_names = ["W", "H"])]
    size: Option<Vec<u32>>,
    /// The camera's image size and pinhole intrinsics, pixels: render for a user's camera (its
    /// calibration, e.g. a ROS CameraInfo's width, height and K matrix's fx, fy, cx, cy). Takes
    /// the place of --size.
    #[arg(long, num_args = 6, value_names = ["W", "H", "FX", "FY", "CX", "CY"],
          conflicts_with = "size", value_parser = armpose_stage::values::non_negative)]
    intrinsics: Option<Vec<f64>>,
    /// Render for the camera of a ROS 2 recording (a `.mcap` file or a rosbag2 folder): the
    /// intrinsics of its first camera info. Takes the place of --size and --intrinsics.
    #[arg(long, conflicts_with_all = ["size", "intrinsics"])]
    intrinsics_from: Option<PathBuf>,
    /// Camera: `link:NAME` (a camera link of the robot), `look-at:EX,EY,EZ:TX,TY,TZ` (fixed, base
    /// frame, metres) or `orbit` / `orbit:DMIN,DMAX` (around the robot). Default: the robot's camera
    /// link if its description names one, else orbit.
    #[arg(long)]
    camera: Option<String>,
    /// Frames per camera pose.
    #[arg(long)]
    camera_every: Option<u64>,
    /// Frames per furniture layout.
    #[arg(long)]
    layout_every: Option<u64>,
    /// Standard deviation of the simulated encoders' constant bias, degrees.
    #[arg(long)]
    encoder_bias_deg: Option<f64>,
    /// An external camera's recorded pose off by a constant calibration error: MM millimetres and
    /// DEG degrees, in directions drawn from the seed (the images and the truth keep the true pose).
    #[arg(long, value_name = "MM,DEG", value_parser = parse_camera_pose_error)]
    camera_pose_error: Option<armpose_synth::CameraPoseError>,
    /// Boxes and cylinders between the camera and the robot, per furniture layout: each stands on
    /// the line of sight to one of the robot's joints at the layout's first frame (labelled
    /// background).
    #[arg(long)]
    occluders: Option<u32>,
    /// A cylinder held in the hand after the description's first `wrist` joint, moving with it
    /// (labelled background).
    #[arg(long)]
    held_object: bool,
    /// A configuration file (JSON): a full synthetic-data configuration, or a dataset's manifest.json
    /// to make that dataset again. Command-line options override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Replace an existing dataset in --out.
    #[arg(long)]
    overwrite: bool,
}

/// `MM,DEG`: two finite numbers, not negative.
fn parse_camera_pose_error(s: &str) -> Result<armpose_synth::CameraPoseError, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("'{s}' is not two numbers MM,DEG"))?;
    match v.as_slice() {
        [mm, deg] if mm.is_finite() && deg.is_finite() && *mm >= 0.0 && *deg >= 0.0 => {
            Ok(armpose_synth::CameraPoseError {
                translation_mm: *mm,
                rotation_deg: *deg,
            })
        }
        _ => Err(format!(
            "'{s}' is not two finite numbers MM,DEG, each at least 0"
        )),
    }
}

fn parse_triple(s: &str) -> anyhow::Result<[f64; 3]> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("'{s}' is not three numbers"))?;
    match v.as_slice() {
        [a, b, c] => Ok([*a, *b, *c]),
        _ => bail!("'{s}' is not three comma-separated numbers"),
    }
}

/// The camera of a ROS 2 recording: its first camera info's.
fn intrinsics_of_recording(path: &std::path::Path) -> anyhow::Result<Intrinsics> {
    use armpose_ros2::RosMessage;
    use armpose_ros2::msg::CameraInfo;
    let rec = armpose_ros2::Recording::open(path)?;
    let topic = rec
        .pick_topic(None, CameraInfo::NAME, "camera info", "--intrinsics")?
        .ok_or_else(|| {
            rec.missing(
                "camera info (the depth camera's intrinsics)",
                CameraInfo::NAME,
            )
        })?;
    let topics = [topic.as_str()];
    let first = rec
        .messages(&topics)?
        .next()
        .ok_or_else(|| rec.missing("camera info message", CameraInfo::NAME))??;
    let info: CameraInfo = armpose_ros2::cdr::decode(&first.data, &topic)?;
    let camera =
        armpose_ros2::convert::intrinsics(&info).map_err(|e| anyhow::anyhow!("{topic}: {e}"))?;
    let h = armpose_stage::frames::depth_header(Default::default(), &camera);
    armpose_stage::checks::check_depth(&h, camera.pixel_count() as usize)
        .map_err(|e| anyhow::anyhow!("{}: {topic}: {e}", path.display()))?;
    Ok(camera)
}

/// The camera of `--intrinsics W H FX FY CX CY`, checked as the stages check a frame's camera.
fn intrinsics_of(k: &[f64]) -> anyhow::Result<Intrinsics> {
    let side = |v: f64, name: &str| {
        if v.fract() != 0.0 || v > f64::from(u32::MAX) {
            anyhow::bail!("--intrinsics: the image {name} {v} is no whole number of pixels");
        }
        Ok(v as u32)
    };
    let camera = Intrinsics {
        width: side(k[0], "width")?,
        height: side(k[1], "height")?,
        fx: k[2],
        fy: k[3],
        cx: k[4],
        cy: k[5],
    };
    let h = armpose_stage::frames::depth_header(Default::default(), &camera);
    armpose_stage::checks::check_depth(&h, camera.pixel_count() as usize)
        .map_err(|e| anyhow::anyhow!("--intrinsics: {e}"))?;
    Ok(camera)
}

fn parse_camera(s: &str, robot: &armpose_robot::Robot) -> anyhow::Result<CameraSpec> {
    if let Some(link) = s.strip_prefix("link:") {
        return Ok(CameraSpec::Link {
            link: link.to_string(),
        });
    }
    if let Some(rest) = s.strip_prefix("look-at:") {
        let (eye, target) = rest
            .split_once(':')
            .context("look-at needs EX,EY,EZ:TX,TY,TZ")?;
        return Ok(CameraSpec::LookAt {
            eye: parse_triple(eye)?,
            target: parse_triple(target)?,
        });
    }
    if s == "orbit" || s.starts_with("orbit:") {
        let mut spec = armpose_synth::camera::default_orbit(robot);
        if let (Some(d), CameraSpec::Orbit { distance_m, .. }) =
            (s.strip_prefix("orbit:"), &mut spec)
        {
            let (a, b) = d.split_once(',').context("orbit distances are DMIN,DMAX")?;
            *distance_m = [a.trim().parse()?, b.trim().parse()?];
        }
        return Ok(spec);
    }
    bail!("unknown camera '{s}': use link:NAME, look-at:EX,EY,EZ:TX,TY,TZ or orbit[:DMIN,DMAX]")
}

fn read_config(path: &PathBuf) -> anyhow::Result<SynthConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    // A dataset manifest carries the configuration under "generator".
    let cfg = value.get("generator").cloned().unwrap_or(value);
    serde_json::from_value(cfg)
        .with_context(|| format!("{}: not a synthetic-data configuration", path.display()))
}

/// Runs `armpose synth`.
pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    let robot = crate::robot_arg::load(args.robot.as_ref())?;
    let mut cfg = match &args.config {
        Some(p) => read_config(p)?,
        None => SynthConfig::defaults_for(&robot),
    };
    cfg.frames = args.frames;
    cfg.seed = args.seed;
    if let Some(b) = args.background {
        cfg.background = b;
    }
    match args.sensor {
        Some(SensorArg::Kinect) => cfg.sensor = SensorModel::kinect(),
        Some(SensorArg::Ideal) => cfg.sensor = SensorModel::ideal(),
        None => {}
    }
    if let Some(fps) = args.fps {
        cfg.fps = fps;
    }
    let perturb = args
        .perturb_pct
        .or_else(|| args.fps.is_some_and(|f| f >= 10.0).then_some(0.0));
    if let Some(pct) = perturb {
        cfg.motion.perturbation = pct / 100.0;
        cfg.camera_jitter_deg = pct / 2.0;
    }
    if let Some(size) = &args.size {
        cfg.intrinsics = Intrinsics::xtion_scaled(size[0], size[1]);
    }
    if let Some(k) = &args.intrinsics {
        cfg.intrinsics = intrinsics_of(k)?;
    }
    if let Some(path) = &args.intrinsics_from {
        cfg.intrinsics = intrinsics_of_recording(path)?;
        eprintln!(
            "rendering for the camera of {}: {}",
            path.display(),
            cfg.intrinsics
        );
    }
    if let Some(c) = &args.camera {
        cfg.camera = parse_camera(c, &robot)?;
    }
    if let Some(n) = args.camera_every {
        cfg.camera_every = n;
    }
    if let Some(n) = args.layout_every {
        cfg.layout_every = n;
    }
    if let Some(b) = args.encoder_bias_deg {
        cfg.encoders.bias_sigma_deg = b;
    }
    if let Some(e) = args.camera_pose_error {
        cfg.camera_pose_error = e;
    }
    if let Some(n) = args.occluders {
        cfg.occluders.count = n;
    }
    if args.held_object {
        cfg.occluders.held_object = true;
    }

    eprintln!(
        "robot '{}' ({} links, {} actuated joints, {} parts, {} estimated joints, {} mesh triangles), table hash {}",
        robot.name,
        robot.links.len(),
        robot.actuated.len(),
        robot.parts.parts.len(),
        robot.parts.estimated.len(),
        robot.mesh_triangles(),
        &robot.table_hash()[..12]
    );
    let bar = crate::progress::frames_bar(cfg.frames, "rendering");
    let start = Instant::now();
    let summary = armpose_synth::write_dataset(&robot, &cfg, &args.out, args.overwrite, &|n| {
        bar.set_position(n)
    })
    .with_context(|| format!("writing dataset {}", args.out.display()))?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    println!(
        "wrote {} frames of '{}' ({}x{}, {} background, {} sensor{}) to {} in {:.1} s ({:.1} frames/s)",
        summary.frames,
        robot.name,
        cfg.intrinsics.width,
        cfg.intrinsics.height,
        match cfg.background {
            Background::Room => "room",
            Background::None => "no",
        },
        if cfg.sensor == SensorModel::ideal() {
            "ideal"
        } else {
            "structured-light"
        },
        match (cfg.occluders.count, cfg.occluders.held_object) {
            (0, false) => String::new(),
            (n, held) => format!(
                ", {n} occluders per layout{}",
                if held { " and a held object" } else { "" }
            ),
        },
        summary.dir.display(),
        secs,
        summary.frames as f64 / secs.max(1e-9)
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intrinsics_are_a_whole_image_size_and_a_plausible_lens() {
        let c = intrinsics_of(&[848.0, 480.0, 421.6, 421.6, 424.3, 238.9]).unwrap();
        assert_eq!((c.width, c.height, c.fx, c.cy), (848, 480, 421.6, 238.9));
        let e = intrinsics_of(&[640.5, 480.0, 580.0, 580.0, 320.0, 240.0]).unwrap_err();
        assert!(e.to_string().contains("width 640.5"), "{e}");
        let e = intrinsics_of(&[640.0, 480.0, 580.0, 580.0, 900.0, 240.0]).unwrap_err();
        assert!(e.to_string().contains("implausible intrinsics"), "{e}");
    }
}
