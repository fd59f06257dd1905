//! The pipeline config (TOML): which robot, forest and source, threads and CPUs per stage, and the
//! executable and arguments of each stage, so that a user's own binary can take a stage's place.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use armpose_capture::{SourceKind, SourceOptions};
use armpose_messages::StageId;
use armpose_stage::ConfigError;
use serde::{Deserialize, Serialize};

/// The default config (models/pipeline.toml): the live synthetic source on the default robot.
pub const DEFAULT_CONFIG: &str = include_str!("../../../../models/pipeline.toml");

/// The whole service set.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PipelineConfig {
    /// Namespace of the topics (services `<namespace>/<topic>`).
    #[serde(default = "default_namespace")]
    pub namespace: String,
    /// The robot (URDF, armpose.toml or directory); empty: the embedded default robot.
    #[serde(default)]
    pub robot: Option<PathBuf>,
    /// The forest file; empty: the shipped forest.
    #[serde(default)]
    pub forest: Option<PathBuf>,
    /// Seconds between the launcher's status lines (0: none).
    #[serde(default = "default_status")]
    pub status_every: f64,
    /// While the set runs, keep idle CPUs able to wake within this many microseconds (Linux PM
    /// QoS through /dev/cpu_dma_latency; 0: idle CPUs poll). Empty: leave power management alone.
    #[serde(default)]
    pub cpu_wakeup_latency_us: Option<u32>,
    /// Run the launcher and every stage under real-time scheduling (SCHED_FIFO) at this
    /// priority (1-99). Empty: ordinary scheduling.
    #[serde(default)]
    pub realtime_priority: Option<i32>,
    pub source: SourceOptions,
    /// The live ROS 2 graph: how the source (`kind = "ros2"`) and the bridge join it, and
    /// whether the corrected pose goes back to it.
    #[serde(default)]
    pub ros2: Ros2Config,
    /// Per stage (capture, classify, vote, kinematics): how to run it.
    #[serde(default)]
    pub stages: BTreeMap<String, StageConfig>,
}

/// How one stage runs.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageConfig {
    /// Worker threads.
    #[serde(default)]
    pub threads: Option<usize>,
    /// CPUs to pin the stage to.
    #[serde(default)]
    pub cpus: Vec<usize>,
    /// The executable (default: the project's stage binary next to `armpose`).
    #[serde(default)]
    pub exec: Option<PathBuf>,
    /// Extra arguments, after the standard ones.
    #[serde(default)]
    pub args: Vec<String>,
}

/// The `[ros2]` table.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Ros2Config {
    /// ROS 2 domain, 0-232 (default: ROS_DOMAIN_ID, else 0); `--domain-id` of the stages.
    #[serde(default)]
    pub domain_id: Option<u16>,
    /// The addresses of this host that DDS may use (default: 127.0.0.1 only); `--interface`.
    #[serde(default)]
    pub interfaces: Vec<std::net::IpAddr>,
    /// Run `armpose bridge ros2` beside the stages, supervised like them: the corrected pose,
    /// the encoders, the joint estimates and the labels on the graph under `/armpose/`.
    #[serde(default)]
    pub publish: bool,
}

impl Ros2Config {
    /// The settings as the capture stage and the bridge take them.
    pub fn dds(&self) -> armpose_capture::DdsSettings {
        armpose_capture::DdsSettings {
            domain_id: self.domain_id,
            interfaces: self.interfaces.clone(),
        }
    }
}

/// What the launcher runs beside the stages.
pub const BRIDGE: &str = "bridge";

fn default_namespace() -> String {
    armpose_messages::DEFAULT_NAMESPACE.into()
}

fn default_status() -> f64 {
    5.0
}

impl PipelineConfig {
    /// The config in `path`, or the default config. Relative paths in a file are taken from its
    /// folder. Every failure is a [`ConfigError`] naming the file.
    pub fn load(path: Option<&Path>) -> anyhow::Result<PipelineConfig> {
        Self::read(path).map_err(|e| ConfigError::new(format!("{e:#}")))
    }

    fn read(path: Option<&Path>) -> anyhow::Result<PipelineConfig> {
        let (text, base) = match path {
            Some(p) => (
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
                // "./x" rather than "x": a bare name would be looked up on PATH when run.
                p.parent().map(|d| {
                    if d.as_os_str().is_empty() {
                        PathBuf::from(".")
                    } else {
                        d.to_path_buf()
                    }
                }),
            ),
            None => (DEFAULT_CONFIG.to_string(), None),
        };
        let name = path.map_or("the default pipeline config".to_string(), |p| {
            p.display().to_string()
        });
        let mut cfg: PipelineConfig =
            toml::from_str(&text).with_context(|| format!("parsing {name}"))?;
        if let Some(base) = base {
            let fix = |p: &mut Option<PathBuf>| {
                if let Some(q) = p.as_mut()
                    && q.is_relative()
                {
                    *q = base.join(&*q);
                }
            };
            fix(&mut cfg.robot);
            fix(&mut cfg.forest);
            fix(&mut cfg.source.data);
            for s in cfg.stages.values_mut() {
                fix(&mut s.exec);
            }
        }
        cfg.validate().with_context(|| format!("in {name}"))?;
        Ok(cfg)
    }

    /// Checks names and values before anything starts.
    pub fn validate(&self) -> anyhow::Result<()> {
        for k in self.stages.keys() {
            if StageId::from_name(k).is_none() {
                let names: Vec<&str> = StageId::ALL.iter().map(|s| s.name()).collect();
                bail!(
                    "unknown stage [stages.{k}]; the stages are {}",
                    names.join(", ")
                );
            }
        }
        // A day at most: longer is no status at all, which 0 says.
        if !armpose_stage::values::is_status_interval(self.status_every) {
            bail!(
                "status_every must be 0 (no status line) or 0.1 to 86400 seconds, got {}",
                self.status_every
            );
        }
        let allowed = nix::sched::sched_getaffinity(nix::unistd::Pid::from_raw(0)).ok();
        let may_run_on = |c: usize| allowed.is_none_or(|set| set.is_set(c).unwrap_or(false));
        for (name, s) in &self.stages {
            if let Some(t) = s.threads
                && !(1..=1024).contains(&t)
            {
                bail!("stages.{name}.threads must be 1 to 1024, got {t}");
            }
            if let Some(c) = s.cpus.iter().find(|&&c| !may_run_on(c)) {
                bail!("stages.{name}.cpus: CPU {c} is not one this machine lets the set run on");
            }
        }
        self.source
            .validate()
            .map_err(|e| anyhow::anyhow!("[source]: {e}"))?;
        if let Some(d) = self.ros2.domain_id
            && d > 232
        {
            bail!("[ros2] domain_id must be 0 to 232, got {d}");
        }
        if let Some(p) = self.realtime_priority {
            armpose_stage::check_realtime_priority(p)
                .map_err(|e| anyhow::anyhow!("realtime_priority: {e}"))?;
        }
        if self.namespace.is_empty() || self.namespace.contains(char::is_whitespace) {
            bail!(
                "namespace must be a non-empty word, got {:?}",
                self.namespace
            );
        }
        Ok(())
    }

    /// Checks what the stages will load before any starts: the robot loads, the forest is
    /// readable and made for that robot, the dataset to replay is there.
    pub fn preflight(&self) -> anyhow::Result<()> {
        let robot =
            armpose_stage::load_robot(self.robot.as_deref(), armpose_models::default_robot)?;
        let header = armpose_models::forest_header(self.forest.as_deref())?;
        let forest = self
            .forest
            .as_ref()
            .map_or(armpose_models::DEFAULT_FOREST_SOURCE.to_string(), |f| {
                f.display().to_string()
            });
        let hash = robot.table_hash();
        if header.robot_name != robot.name || !header.robot_hash.eq_ignore_ascii_case(&hash) {
            bail!(
                "forest {forest} was trained for robot {}, this pipeline runs {}",
                armpose_forest::error::robot_label(&header.robot_name, &header.robot_hash),
                armpose_forest::error::robot_label(&robot.name, &hash)
            );
        }
        // The source's camera must be the one the forest was trained for.
        let same_camera = |d: &Path, camera: &armpose_robot::Intrinsics| match &header.camera {
            Some(trained) if !trained.same_camera(camera) => bail!(
                "source data {} was taken with the camera {camera}, but forest {forest} was \
                 trained for {trained}: train a forest for this camera (docs/robots.md)",
                d.display()
            ),
            _ => Ok(()),
        };
        match (&self.source.data, self.source.kind) {
            (Some(d), SourceKind::Mcap) => {
                let topics = armpose_capture::mcap_source::McapTopics {
                    depth: self.source.depth_topic.clone(),
                    camera_info: self.source.camera_info_topic.clone(),
                    joints: self.source.joints_topic.clone(),
                };
                let source = armpose_capture::mcap_source::McapSource::open(d, &topics, &robot)?;
                same_camera(d, &source.camera())?;
            }
            (Some(d), SourceKind::Replay) => {
                if !d.is_dir() {
                    bail!("source data {} is no dataset folder", d.display());
                }
                same_camera(d, &armpose_dataset::Dataset::open(d)?.manifest().camera)?;
            }
            _ => {}
        }
        Ok(())
    }

    /// The command line of a stage: its executable and arguments. By default a stage runs as
    /// `<armpose> stage <name>` (`armpose` being `launcher`, the running executable, so that the
    /// stages always match it); `exec` names another binary taking the same options.
    pub fn command(&self, stage: StageId, launcher: &Path) -> (PathBuf, Vec<String>) {
        let sc = self.stages.get(stage.name()).cloned().unwrap_or_default();
        let (exe, mut args) = match &sc.exec {
            Some(e) => (e.clone(), Vec::new()),
            None => (
                launcher.to_path_buf(),
                vec!["stage".to_string(), stage.name().to_string()],
            ),
        };
        args.extend([
            "--namespace".to_string(),
            self.namespace.clone(),
            "--threads".into(),
            sc.threads.unwrap_or(1).to_string(),
            "--status-every".into(),
            self.status_every.max(1.0).to_string(),
        ]);
        if let Some(r) = &self.robot {
            args.extend(["--robot".into(), r.display().to_string()]);
        }
        if let Some(p) = self.realtime_priority {
            args.extend(["--rt-priority".into(), p.to_string()]);
        }
        if !sc.cpus.is_empty() {
            let cpus: Vec<String> = sc.cpus.iter().map(|c| c.to_string()).collect();
            args.extend(["--cpus".into(), cpus.join(",")]);
        }
        match stage {
            StageId::Capture => {
                args.extend(self.source.to_args());
                if self.source.kind == SourceKind::Ros2 {
                    args.extend(self.ros2.dds().to_args());
                }
            }
            // Classify reads the forest's trees, kinematics the position scale stored with them.
            StageId::Classify | StageId::Kinematics => {
                if let Some(f) = &self.forest {
                    args.extend(["--forest".into(), f.display().to_string()]);
                }
            }
            StageId::Vote => {}
        }
        args.extend(sc.args.iter().cloned());
        (exe, args)
    }

    /// Every process the launcher supervises, downstream first so that no frame of the source is
    /// missed: the bridge (with `[ros2] publish`), then the stages from kinematics to capture;
    /// each with its name, executable and arguments.
    pub fn children(&self, launcher: &Path) -> Vec<(String, PathBuf, Vec<String>)> {
        let mut out = Vec::new();
        if self.ros2.publish {
            let mut args = vec![
                "bridge".to_string(),
                "ros2".to_string(),
                "--namespace".to_string(),
                self.namespace.clone(),
            ];
            if let Some(r) = &self.robot {
                args.extend(["--robot".into(), r.display().to_string()]);
            }
            args.extend(self.ros2.dds().to_args());
            out.push((BRIDGE.to_string(), launcher.to_path_buf(), args));
        }
        for &id in StageId::ALL.iter().rev() {
            let (exe, args) = self.command(id, launcher);
            out.push((id.name().to_string(), exe, args));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_parses_and_names_every_stage() {
        let mut cfg = PipelineConfig::load(None).unwrap();
        assert_eq!(cfg.source.kind, SourceKind::Synthetic);
        // The default set keeps idle CPUs polling; a config without the key leaves them alone.
        assert_eq!(cfg.cpu_wakeup_latency_us, Some(0));
        let bare: PipelineConfig = toml::from_str("[source]\nkind = \"synthetic\"\n").unwrap();
        assert_eq!(bare.cpu_wakeup_latency_us, None);
        let neg = toml::from_str::<PipelineConfig>(
            "cpu_wakeup_latency_us = -1\n[source]\nkind = \"synthetic\"\n",
        );
        assert!(
            neg.unwrap_err()
                .to_string()
                .contains("cpu_wakeup_latency_us")
        );
        let (exe, args) = cfg.command(StageId::Classify, Path::new("/bin/armpose"));
        assert_eq!(exe, Path::new("/bin/armpose"));
        assert_eq!(&args[..2], ["stage", "classify"]);
        assert!(
            args.windows(2)
                .any(|w| w[0] == "--namespace" && w[1] == cfg.namespace)
        );
        // Real-time scheduling reaches the stages as the standard option.
        cfg.realtime_priority = Some(7);
        let (_, args) = cfg.command(StageId::Kinematics, Path::new("/bin/armpose"));
        assert!(
            args.windows(2)
                .any(|w| w[0] == "--rt-priority" && w[1] == "7")
        );
        cfg.realtime_priority = Some(0);
        assert!(
            cfg.validate()
                .unwrap_err()
                .to_string()
                .contains("realtime_priority")
        );
        cfg.realtime_priority = None;
        let (_, args) = cfg.command(StageId::Kinematics, Path::new("/bin/armpose"));
        assert!(!args.iter().any(|a| a == "--rt-priority"));
        cfg.stages.get_mut("vote").unwrap().exec = Some("/opt/my-vote".into());
        let (exe, args) = cfg.command(StageId::Vote, Path::new("/bin/armpose"));
        assert_eq!(exe, Path::new("/opt/my-vote"));
        assert_eq!(args[0], "--namespace");
    }

    #[test]
    fn the_forest_reaches_classify_and_kinematics_and_a_stages_args_come_last() {
        let mut cfg = PipelineConfig::load(None).unwrap();
        cfg.forest = Some("/data/scaled.forest".into());
        cfg.stages.get_mut("kinematics").unwrap().args =
            vec!["--position-sigma".into(), "0.04".into()];
        for id in [StageId::Classify, StageId::Kinematics] {
            let (_, args) = cfg.command(id, Path::new("/bin/armpose"));
            assert!(
                args.windows(2)
                    .any(|w| w[0] == "--forest" && w[1] == "/data/scaled.forest"),
                "{id:?}: {args:?}"
            );
        }
        let (_, args) = cfg.command(StageId::Kinematics, Path::new("/bin/armpose"));
        // The stage's own options follow, so that they win (the stage takes the last).
        assert_eq!(&args[args.len() - 2..], ["--position-sigma", "0.04"]);
        let (_, args) = cfg.command(StageId::Vote, Path::new("/bin/armpose"));
        assert!(!args.iter().any(|a| a == "--forest"));
    }

    #[test]
    fn preflight_names_a_forest_of_another_robot_and_a_missing_dataset() {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = PipelineConfig::load(None).unwrap();
        cfg.preflight().unwrap();
        cfg.forest = Some(dir.path().join("missing.forest"));
        let e = format!("{:#}", cfg.preflight().unwrap_err());
        assert!(e.contains("missing.forest"), "{e}");
        cfg.forest = None;
        cfg.source.kind = SourceKind::Replay;
        cfg.source.data = Some(dir.path().join("nowhere"));
        let e = format!("{:#}", cfg.preflight().unwrap_err());
        assert!(e.contains("nowhere"), "{e}");
    }

    #[test]
    fn preflight_refuses_a_dataset_of_another_camera_than_the_forests() {
        use armpose_dataset::{DatasetWriter, FrameRecord, Manifest, RobotRef, encode_frame};
        let dir = tempfile::tempdir().unwrap();
        let robot = armpose_models::default_robot().unwrap();
        let write = |name: &str, camera: armpose_robot::Intrinsics| {
            let path = dir.path().join(name);
            let r = RobotRef {
                name: robot.name.clone(),
                hash: robot.table_hash(),
                source: None,
            };
            let mut w = DatasetWriter::create(&path, Manifest::new(r, camera, 30.0)).unwrap();
            let n = camera.pixel_count() as usize;
            let frame = encode_frame(camera.width, camera.height, &vec![1000; n], None).unwrap();
            let record = FrameRecord {
                seq: 0,
                timestamp_s: 0.0,
                encoders: Default::default(),
                camera_pose: None,
                truth: None,
            };
            w.write_frame(record, &frame).unwrap();
            w.finish().unwrap();
            path
        };
        let mut cfg = PipelineConfig::load(None).unwrap();
        cfg.source.kind = SourceKind::Replay;
        cfg.source.data = Some(write("xtion", armpose_robot::Intrinsics::xtion()));
        cfg.preflight().unwrap();
        let big = armpose_robot::Intrinsics::xtion_scaled(1280, 960);
        cfg.source.data = Some(write("big", big));
        let e = format!("{:#}", cfg.preflight().unwrap_err());
        assert!(
            e.contains("big") && e.contains("1280x960 px, fx 1160") && e.contains("640x480 px"),
            "{e}"
        );
    }

    #[test]
    fn preflight_refuses_a_recording_without_the_encoders() {
        use armpose_ros2::msg::{Header, Image};
        use armpose_ros2::{RecordingWriter, convert};
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no-joints.mcap");
        let mut w = RecordingWriter::create(&path).unwrap();
        let camera = armpose_robot::Intrinsics::xtion();
        let header = Header {
            frame_id: "camera_optical".into(),
            ..Default::default()
        };
        let mut info = w.channel("/camera/depth/camera_info", false).unwrap();
        let mut depth = w.channel::<Image>("/camera/depth/image", false).unwrap();
        w.write(&mut info, &convert::camera_info(header.clone(), &camera), 1)
            .unwrap();
        let px = vec![1000u16; camera.pixel_count() as usize];
        let image = convert::depth_image(header, camera.width, camera.height, &px);
        w.write(&mut depth, &image, 1).unwrap();
        w.finish().unwrap();
        let mut cfg = PipelineConfig::load(None).unwrap();
        cfg.source.kind = SourceKind::Mcap;
        cfg.source.data = Some(path);
        let e = format!("{:#}", cfg.preflight().unwrap_err());
        assert!(
            e.contains("no-joints.mcap has no joint states")
                && e.contains("/camera/depth/image (sensor_msgs/msg/Image, 1 messages)"),
            "{e}"
        );
    }

    #[test]
    fn a_live_ros2_source_and_the_bridge_get_the_ros2_table() {
        let cfg: PipelineConfig = toml::from_str(
            "[source]\nkind = \"ros2\"\ndepth_topic = \"/cam/depth\"\n\
             [ros2]\ndomain_id = 7\ninterfaces = [\"127.0.0.1\"]\npublish = true\n",
        )
        .unwrap();
        cfg.validate().unwrap();
        let children = cfg.children(Path::new("/bin/armpose"));
        let names: Vec<&str> = children.iter().map(|c| c.0.as_str()).collect();
        assert_eq!(
            names,
            ["bridge", "kinematics", "vote", "classify", "capture"]
        );
        let joined = |args: &[String]| args.join(" ");
        assert!(
            joined(&children[0].2).starts_with("bridge ros2 --namespace armpose")
                && joined(&children[0].2).ends_with("--domain-id 7 --interface 127.0.0.1"),
            "{:?}",
            children[0].2
        );
        let capture = joined(&children[4].2);
        assert!(
            capture.contains("--source ros2 --depth-topic /cam/depth")
                && capture.contains("--domain-id 7 --interface 127.0.0.1"),
            "{capture}"
        );
        // Without publish, no bridge; a domain ROS 2 does not have is refused.
        let mut quiet = cfg.clone();
        quiet.ros2.publish = false;
        assert_eq!(quiet.children(Path::new("/bin/armpose")).len(), 4);
        quiet.ros2.domain_id = Some(300);
        assert!(
            quiet
                .validate()
                .unwrap_err()
                .to_string()
                .contains("domain_id")
        );
        assert!(
            toml::from_str::<PipelineConfig>("[source]\nkind = \"ros2\"\n[ros2]\npeers = []\n")
                .is_err()
        );
    }

    #[test]
    fn unknown_stage_and_bad_source_are_refused() {
        let mut cfg = PipelineConfig::load(None).unwrap();
        cfg.stages.insert("clasify".into(), StageConfig::default());
        assert!(cfg.validate().unwrap_err().to_string().contains("clasify"));
        let mut cfg = PipelineConfig::load(None).unwrap();
        cfg.source.kind = SourceKind::Replay;
        assert!(cfg.validate().unwrap_err().to_string().contains("data"));
    }

    #[test]
    fn a_status_interval_or_a_rate_that_no_clock_keeps_is_refused() {
        for bad in [f64::NAN, f64::INFINITY, -1.0, 1e20] {
            let mut cfg = PipelineConfig::load(None).unwrap();
            cfg.status_every = bad;
            let e = cfg.validate().unwrap_err().to_string();
            assert!(e.contains("status_every"), "{bad}: {e}");
        }
        let mut cfg = PipelineConfig::load(None).unwrap();
        cfg.status_every = 0.0;
        cfg.validate().unwrap();
        // A rate whose period no clock can keep (1e-300 Hz panicked capture, again and again).
        for bad in [1e-300, 0.0, f64::NAN, 1e9] {
            let mut cfg = PipelineConfig::load(None).unwrap();
            cfg.source.rate_hz = Some(bad);
            let e = cfg.validate().unwrap_err().to_string();
            assert!(e.contains("rate_hz"), "{bad}: {e}");
        }
        // Thread counts and CPUs a stage cannot have.
        let mut cfg = PipelineConfig::load(None).unwrap();
        cfg.stages.get_mut("classify").unwrap().threads = Some(0);
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("stages.classify.threads"), "{e}");
        let mut cfg = PipelineConfig::load(None).unwrap();
        cfg.stages.get_mut("vote").unwrap().cpus = vec![0, 100_000];
        let e = cfg.validate().unwrap_err().to_string();
        assert!(
            e.contains("stages.vote.cpus") && e.contains("100000"),
            "{e}"
        );
    }
}
