//! What a source is: its kind, data, rate and looping, in one place for both of its spellings,
//! the capture stage's options (`--source replay --data DIR --rate 30`) and a pipeline config's
//! `[source]` table (`kind = "replay"`, `data = "DIR"`, `rate_hz = 30`), so that the launcher
//! hands a config's source to the stage without spelling its options again.

use std::path::PathBuf;

/// The frame rates a source can keep (a frame period from 0.1 ms to 100 s).
pub const RATE_HZ: std::ops::RangeInclusive<f64> = 0.01..=10_000.0;

/// The live renderer's default seed.
pub const DEFAULT_SEED: u64 = 7;

/// Where a capture stage's frames come from (`--source`; `kind` in a pipeline config's `[source]`).
#[derive(
    clap::ValueEnum, serde::Serialize, serde::Deserialize, Debug, Clone, Copy, PartialEq, Eq,
)]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    /// The robot rendered live along a trajectory, with simulated encoders.
    Synthetic,
    /// A dataset directory (`--data`).
    Replay,
    /// A ROS 2 recording (`--data`: a `.mcap` file, or a rosbag2 folder holding one).
    Mcap,
    /// A live ROS 2 graph (DDS): the camera driver's depth images and camera info, the arm
    /// driver's joint states, `/tf` and `/tf_static` (see [`DdsSettings`]).
    Ros2,
}

impl SourceKind {
    /// The kind's name, as options and configs spell it.
    pub fn as_str(self) -> &'static str {
        match self {
            SourceKind::Synthetic => "synthetic",
            SourceKind::Replay => "replay",
            SourceKind::Mcap => "mcap",
            SourceKind::Ros2 => "ros2",
        }
    }

    /// Whether the source reads ROS 2 topics (a recording's or a live graph's).
    pub fn reads_topics(self) -> bool {
        matches!(self, SourceKind::Mcap | SourceKind::Ros2)
    }
}

/// A source: the capture stage's options and a pipeline config's `[source]` table.
#[derive(clap::Args, serde::Serialize, serde::Deserialize, Debug, Clone, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SourceOptions {
    /// Where frames come from.
    #[arg(long = "source", value_enum, default_value_t = SourceKind::Synthetic)]
    pub kind: SourceKind,
    /// The dataset directory (replay) or the ROS 2 recording (mcap: a `.mcap` file, or a rosbag2
    /// folder holding one) to play.
    #[arg(long)]
    #[serde(default)]
    pub data: Option<PathBuf>,
    /// mcap, ros2: the depth topic (`sensor_msgs/msg/Image`, 16UC1 or 32FC1; default: the one
    /// image topic).
    #[arg(long)]
    #[serde(default)]
    pub depth_topic: Option<String>,
    /// mcap, ros2: the depth camera's `sensor_msgs/msg/CameraInfo` topic (default: the one there
    /// is; ros2: the depth topic's sibling `camera_info`).
    #[arg(long)]
    #[serde(default)]
    pub camera_info_topic: Option<String>,
    /// mcap, ros2: the encoders' `sensor_msgs/msg/JointState` topic (default: the one there is).
    #[arg(long)]
    #[serde(default)]
    pub joints_topic: Option<String>,
    /// Frames per second (default: the dataset's recorded rate; 5 for the live renderer).
    #[arg(long = "rate", value_parser = armpose_stage::values::within(*RATE_HZ.start(), *RATE_HZ.end()))]
    #[serde(default)]
    pub rate_hz: Option<f64>,
    /// Replay: start again at the end.
    #[arg(long = "loop")]
    #[serde(default, rename = "loop")]
    pub looping: bool,
    /// Stop after this many frames (0: the dataset once, or endless when looping or live).
    #[arg(long, default_value_t = 0)]
    #[serde(default)]
    pub frames: u64,
    /// Send frame n+1 only once the pose of frame n has arrived (tests and benchmarks only).
    #[arg(long)]
    #[serde(default)]
    pub lockstep: bool,
    /// Lockstep: also wait until `armpose record --format mcap` has written frame n, so that the
    /// recording loses no frame however slowly it writes.
    #[arg(long, requires = "lockstep")]
    #[serde(default)]
    pub lockstep_recorder: bool,
    /// Live renderer: the synthetic sequence's seed.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    #[serde(default = "default_seed")]
    pub seed: u64,
}

/// How a process joins the ROS 2 graph (DDS): the capture stage's `--source ros2` and
/// `armpose bridge ros2` take these as options, a pipeline config as its `[ros2]` table.
#[derive(clap::Args, serde::Serialize, serde::Deserialize, Debug, Clone, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DdsSettings {
    /// ROS 2 domain (0-232; default: ROS_DOMAIN_ID, else 0).
    #[arg(long, value_parser = clap::value_parser!(u16).range(0..=232))]
    #[serde(default)]
    pub domain_id: Option<u16>,
    /// An address of this host that DDS may use, repeatable (default: 127.0.0.1 only, this host's
    /// own graph; name the robot network's address to reach other hosts).
    #[arg(long = "interface")]
    #[serde(default)]
    pub interfaces: Vec<std::net::IpAddr>,
}

impl DdsSettings {
    /// The options that give these settings.
    pub fn to_args(&self) -> Vec<String> {
        let mut args = Vec::new();
        if let Some(d) = self.domain_id {
            args.extend(["--domain-id".to_string(), d.to_string()]);
        }
        for i in &self.interfaces {
            args.extend(["--interface".to_string(), i.to_string()]);
        }
        args
    }

    /// The participant's options: the domain given, else ROS_DOMAIN_ID, else 0; the interfaces
    /// given, else 127.0.0.1.
    pub fn options(&self) -> Result<armpose_dds::DdsOptions, armpose_dds::DdsError> {
        let mut o = armpose_dds::DdsOptions::from_env()?;
        if let Some(d) = self.domain_id {
            o.domain_id = d;
        }
        if !self.interfaces.is_empty() {
            o.interfaces = self.interfaces.clone();
        }
        Ok(o)
    }
}

fn default_seed() -> u64 {
    DEFAULT_SEED
}

impl SourceOptions {
    /// Checks what parsing alone does not: a replay names its data, a rate is one a clock keeps.
    pub fn validate(&self) -> Result<(), String> {
        match (self.kind, &self.data) {
            (SourceKind::Replay | SourceKind::Mcap, None) => {
                return Err(format!(
                    "a {} source needs its data (--data PATH; `data = \"PATH\"`)",
                    self.kind.as_str()
                ));
            }
            (SourceKind::Ros2 | SourceKind::Synthetic, Some(d)) => {
                return Err(format!(
                    "a {} source reads no data, but {} is given",
                    self.kind.as_str(),
                    d.display()
                ));
            }
            _ => {}
        }
        if self.kind == SourceKind::Ros2 && (self.looping || self.lockstep) {
            return Err("a live ros2 source neither loops nor runs in lockstep".into());
        }
        if !self.kind.reads_topics()
            && let Some(t) = [
                &self.depth_topic,
                &self.camera_info_topic,
                &self.joints_topic,
            ]
            .into_iter()
            .flatten()
            .next()
        {
            return Err(format!(
                "topic {t} is given, but only an mcap or ros2 source reads topics (--source mcap, \
                 --source ros2)"
            ));
        }
        if self.lockstep_recorder && !self.lockstep {
            return Err("lockstep_recorder needs lockstep = true (--lockstep)".into());
        }
        if let Some(r) = self.rate_hz
            && !RATE_HZ.contains(&r)
        {
            return Err(format!(
                "a source's rate (--rate; `rate_hz`) must be {} to {} frames per second, got {r:?}",
                RATE_HZ.start(),
                RATE_HZ.end()
            ));
        }
        Ok(())
    }

    /// The capture stage's command-line options that give this source.
    pub fn to_args(&self) -> Vec<String> {
        let mut args = vec!["--source".to_string(), self.kind.as_str().to_string()];
        if let Some(d) = &self.data {
            args.extend(["--data".into(), d.display().to_string()]);
        }
        for (option, topic) in [
            ("--depth-topic", &self.depth_topic),
            ("--camera-info-topic", &self.camera_info_topic),
            ("--joints-topic", &self.joints_topic),
        ] {
            if let Some(t) = topic {
                args.extend([option.to_string(), t.clone()]);
            }
        }
        if let Some(r) = self.rate_hz {
            args.extend(["--rate".into(), r.to_string()]);
        }
        if self.looping {
            args.push("--loop".into());
        }
        if self.frames > 0 {
            args.extend(["--frames".into(), self.frames.to_string()]);
        }
        if self.lockstep {
            args.push("--lockstep".into());
        }
        if self.lockstep_recorder {
            args.push("--lockstep-recorder".into());
        }
        args.extend(["--seed".into(), self.seed.to_string()]);
        args
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        source: SourceOptions,
    }

    /// A config's source reaches the stage as the same source.
    #[test]
    fn a_configs_source_passed_as_options_is_the_same_source() {
        for text in [
            "kind = \"synthetic\"\n",
            "kind = \"synthetic\"\nseed = 11\nrate_hz = 12.5\nframes = 40\nlockstep = true\n",
            "kind = \"synthetic\"\nlockstep = true\nlockstep_recorder = true\n",
            "kind = \"replay\"\ndata = \"/data/a b\"\nloop = true\nrate_hz = 0.01\n",
            "kind = \"mcap\"\ndata = \"r.mcap\"\ndepth_topic = \"/d\"\njoints_topic = \"/j\"\n",
            "kind = \"ros2\"\ndepth_topic = \"/camera/depth/image_raw\"\n",
        ] {
            let from_config: SourceOptions = toml::from_str(text).unwrap();
            let argv = std::iter::once("capture".to_string()).chain(from_config.to_args());
            let from_options = Cli::try_parse_from(argv).unwrap().source;
            assert_eq!(from_options, from_config, "{text}");
        }
    }

    #[test]
    fn a_replay_without_data_or_a_rate_no_clock_keeps_is_refused() {
        let replay: SourceOptions = toml::from_str("kind = \"replay\"\n").unwrap();
        assert!(replay.validate().unwrap_err().contains("data"));
        let topic: SourceOptions =
            toml::from_str("kind = \"replay\"\ndata = \"d\"\ndepth_topic = \"/x\"\n").unwrap();
        assert!(topic.validate().unwrap_err().contains("/x"));
        let fast: SourceOptions = toml::from_str("kind = \"synthetic\"\nrate_hz = 1e9\n").unwrap();
        assert!(fast.validate().unwrap_err().contains("rate"));
        assert!(toml::from_str::<SourceOptions>("kind = \"synthetic\"\nrate = 5\n").is_err());
        let live: SourceOptions = toml::from_str("kind = \"ros2\"\n").unwrap();
        assert_eq!(live.validate(), Ok(()), "a live source needs no data");
        let live_data: SourceOptions = toml::from_str("kind = \"ros2\"\ndata = \"d\"\n").unwrap();
        assert!(live_data.validate().unwrap_err().contains("reads no data"));
        let live_loop: SourceOptions = toml::from_str("kind = \"ros2\"\nloop = true\n").unwrap();
        assert!(live_loop.validate().is_err());
    }
}
