//! What can go wrong reading or writing a ROS 2 recording; every error names the file or topic.

use std::path::PathBuf;

/// An error of a recording, naming the file, topic or message concerned.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: no .mcap file in this folder (a rosbag2 folder holds one)")]
    NoMcapInFolder { path: PathBuf },
    #[error("{path}: {count} .mcap files in this folder ({names}); name the one to read")]
    SeveralMcapsInFolder {
        path: PathBuf,
        count: usize,
        names: String,
    },
    #[error("{path}: not an MCAP file ({what})")]
    NotMcap { path: PathBuf, what: String },
    #[error("{path}: {what}")]
    Mcap { path: PathBuf, what: String },
    #[error("{topic}: message encoding {encoding:?}, expected \"cdr\" (a ROS 2 recording)")]
    NotCdr { topic: String, encoding: String },
    #[error("{topic}: {what}")]
    Decode { topic: String, what: String },
    #[error("encoding a {type_name} message: {what}")]
    Encode { type_name: String, what: String },
    #[error("{topic}: {what}")]
    Content { topic: String, what: String },
    #[error(
        "{path} has no {what}{hint}; its topics: {topics}",
        hint = if hint.is_empty() { String::new() } else { format!(" ({hint})") }
    )]
    Missing {
        path: PathBuf,
        what: String,
        hint: String,
        topics: String,
    },
    #[error("writing {path}: {what}")]
    Write { path: PathBuf, what: String },
}
