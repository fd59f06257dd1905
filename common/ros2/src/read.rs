//! Reading a ROS 2 recording: an MCAP file, or a rosbag2 folder holding one, mapped into memory;
//! its channels (topic, message type, count) and their messages in log-time order.

use std::borrow::Cow;
use std::cell::Cell;
use std::fs::File;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::Ros2Error;

thread_local! {
    static GUARDED: Cell<bool> = const { Cell::new(false) };
}

/// Whether this thread is inside a call into the MCAP parser whose panic is caught and becomes an
/// error (the parser panics on some corrupt or cut-short files): for a panic hook that would
/// otherwise abort, as a fuzzer's does.
pub fn in_guarded_read() -> bool {
    GUARDED.with(Cell::get)
}

/// Runs `f`, a call into the MCAP parser, turning a panic into an error message.
fn guarded<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    GUARDED.with(|g| g.set(true));
    let r = catch_unwind(AssertUnwindSafe(f));
    GUARDED.with(|g| g.set(false));
    r.map_err(|p| {
        let why = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown".into());
        format!("a corrupt or cut-short record (the MCAP reader failed: {why})")
    })
}

/// The most a chunk may hold uncompressed, 256 MiB (the parser allocates what a chunk claims;
/// rosbag2 writes chunks of a few MiB, or one large message each).
pub const MAX_CHUNK_BYTES: u64 = 1 << 28;
/// The most a compressed chunk may claim to grow by (zstd and lz4 reach some hundreds on
/// depth images that are mostly no return).
const MAX_CHUNK_RATIO: u64 = 4096;

/// A top-level record's length from which a file is refused, 256 TiB (a cut-short recording's
/// last record may claim more than the file holds, but never this).
const MAX_RECORD_BYTES: u64 = 1 << 48;

/// The longest compression name a chunk may claim; MCAP's are "", "zstd" and "lz4".
const MAX_COMPRESSION_NAME: usize = 64;

/// Checks each chunk before the parser reads it, since the parser allocates what a chunk and its
/// records claim: the chunk's uncompressed size must fit its compressed size, and each record in
/// it must fit the chunk. The top-level records are walked by their lengths from the start and
/// from where the footer says the summary starts, as the parser reads both (a record cut short
/// ends a walk; the parser reports it); a chunk cut short is checked as far as it decodes.
fn check_chunks(map: &[u8]) -> Result<(), String> {
    check_chunks_from(map, mcap::MAGIC.len())?;
    match summary_start(map) {
        Some(start) => check_chunks_from(map, start),
        None => Ok(()),
    }
}

/// Where the footer (opcode, length, summary start, summary offset start, CRC; then the magic)
/// says the summary section starts, if that lies inside the file before the footer.
fn summary_start(map: &[u8]) -> Option<usize> {
    const FOOTER_LEN: usize = 1 + 8 + 8 + 8 + 4;
    let footer = map.len().checked_sub(mcap::MAGIC.len() + FOOTER_LEN)?;
    if map.get(footer) != Some(&0x02) {
        return None;
    }
    let start = map.get(footer + 9..footer + 17)?;
    let start = usize::try_from(u64::from_le_bytes(start.try_into().ok()?)).ok()?;
    (start >= mcap::MAGIC.len() && start < footer).then_some(start)
}

/// [`check_chunks`] on the records that follow one another from byte `at`.
fn check_chunks_from(map: &[u8], mut at: usize) -> Result<(), String> {
    let u64_at = |o: usize| {
        map.get(o..o + 8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8")))
    };
    let u32_at = |o: usize| {
        map.get(o..o + 4)
            .map(|b| u32::from_le_bytes(b.try_into().expect("4")))
    };
    while let (Some(&op), Some(len)) = (map.get(at), u64_at(at + 1)) {
        let body = at + 9;
        // A chunk: start and end time, uncompressed size, CRC, compression, compressed records.
        if op == 0x06 {
            let size = u64_at(body + 16);
            let name_len = u32_at(body + 28).map(|n| n as usize);
            // The parser's summary reader allocates the chunk header the name's length claims.
            if let Some(n) = name_len.filter(|&n| n > MAX_COMPRESSION_NAME) {
                return Err(format!(
                    "a chunk at byte {at} claims a compression name of {n} bytes (\"zstd\", \"lz4\" or none)"
                ));
            }
            let name = name_len.and_then(|n| map.get(body + 32..body + 32 + n));
            let compressed = name_len.and_then(|n| u64_at(body + 40 + n - 8));
            if let (Some(size), Some(name), Some(compressed)) = (size, name, compressed) {
                let limit = compressed
                    .saturating_mul(MAX_CHUNK_RATIO)
                    .clamp(1 << 20, MAX_CHUNK_BYTES);
                if size > limit {
                    return Err(format!(
                        "a chunk at byte {at} claims {size} bytes uncompressed from {compressed} \
                         (at most {limit} are read)"
                    ));
                }
                let start = body + 40 + name.len();
                let data_end = usize::try_from(compressed)
                    .ok()
                    .and_then(|c| start.checked_add(c))
                    .map_or(map.len(), |e| e.min(map.len()));
                let data = map.get(start..data_end).unwrap_or(&[]);
                let whole = data.len() as u64 == compressed;
                check_chunk_records(data, name, size, whole)
                    .map_err(|e| format!("a chunk at byte {at}: {e}"))?;
            }
        }
        // A length near 2^64 makes the parser's position wrap around to bytes it has read.
        if len >= MAX_RECORD_BYTES {
            return Err(format!(
                "a record at byte {at} claims {len} bytes (no recording is that long)"
            ));
        }
        match usize::try_from(len).ok().and_then(|l| body.checked_add(l)) {
            Some(end) if end <= map.len() => at = end,
            _ => break,
        }
    }
    Ok(())
}

/// Checks that each record in a chunk's `data` (compressed with `compression`, `size` bytes
/// uncompressed) fits in the chunk, as far as the data decodes; a `whole` chunk (not cut short)
/// must decode to its size (the parser can spin on a corrupt stream).
fn check_chunk_records(
    data: &[u8],
    compression: &[u8],
    size: u64,
    whole: bool,
) -> Result<(), String> {
    use std::io::Read;
    let mut plain = Vec::new();
    let mut reader: Box<dyn Read + '_> = match compression {
        b"" => Box::new(data),
        b"zstd" => Box::new(zstd::stream::read::Decoder::new(data).map_err(|e| e.to_string())?),
        b"lz4" => Box::new(lz4::Decoder::new(data).map_err(|e| e.to_string())?),
        // The parser refuses other compressions itself.
        _ => return Ok(()),
    };
    // A chunk cut short may end in the middle of its stream, but what it holds must decode.
    match reader.by_ref().take(size).read_to_end(&mut plain) {
        Err(e) if whole || e.kind() != std::io::ErrorKind::UnexpectedEof => {
            return Err(format!("its data does not decompress: {e}"));
        }
        Ok(n) if whole && n as u64 != size => {
            return Err(format!("its data decompresses to {n} bytes, not {size}"));
        }
        // The parser's decoder spins on a stream that holds more than the chunk's size.
        Ok(_) if whole && reader.read(&mut [0u8; 1]).is_ok_and(|n| n > 0) => {
            return Err(format!("its data decompresses to more than {size} bytes"));
        }
        _ => {}
    }
    let mut at = 0usize;
    while let Some(len) = plain.get(at + 1..at + 9) {
        let len = u64::from_le_bytes(len.try_into().expect("8"));
        let remaining = size.saturating_sub(at as u64 + 9);
        if len > remaining {
            return Err(format!(
                "a record at byte {at} of its {size} claims {len} bytes, more than the chunk holds"
            ));
        }
        at += 9 + len as usize;
    }
    Ok(())
}

/// A channel of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    /// The message type (`sensor_msgs/msg/Image`), empty without a schema.
    pub schema: String,
    pub message_encoding: String,
    /// Messages on it, when the file's summary counts them.
    pub messages: Option<u64>,
}

/// A message of a recording.
pub struct RawMessage<'a> {
    pub channel: Arc<mcap::Channel<'a>>,
    pub log_time_ns: u64,
    pub data: Cow<'a, [u8]>,
}

/// An MCAP recording opened for reading.
pub struct Recording {
    path: PathBuf,
    map: memmap2::Mmap,
    channels: Vec<ChannelInfo>,
}

/// The MCAP file of `path`: the path itself, or the one `.mcap` file in a folder.
pub fn mcap_file(path: &Path) -> Result<PathBuf, Ros2Error> {
    if !path.is_dir() {
        return Ok(path.to_path_buf());
    }
    let io = |source| Ros2Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut found: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    found.sort();
    match found.len() {
        0 => Err(Ros2Error::NoMcapInFolder {
            path: path.to_path_buf(),
        }),
        1 => Ok(found.remove(0)),
        n => Err(Ros2Error::SeveralMcapsInFolder {
            path: path.to_path_buf(),
            count: n,
            names: found
                .iter()
                .filter_map(|p| p.file_name().map(|f| f.to_string_lossy().into_owned()))
                .collect::<Vec<_>>()
                .join(", "),
        }),
    }
}

impl Recording {
    /// Opens a `.mcap` file or a rosbag2 folder holding one, and lists its channels.
    pub fn open(path: &Path) -> Result<Recording, Ros2Error> {
        let path = mcap_file(path)?;
        let file = File::open(&path).map_err(|source| Ros2Error::Io {
            path: path.clone(),
            source,
        })?;
        // SAFETY: the map is read only; a recording changed by another process while it is read
        // gives wrong messages (caught by the decoders and CRCs), never unsafety in this process
        // beyond what any reader of a changing file sees.
        let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|source| Ros2Error::Io {
            path: path.clone(),
            source,
        })?;
        if !map.starts_with(mcap::MAGIC) {
            return Err(Ros2Error::NotMcap {
                path,
                what: "it does not start with the MCAP magic bytes".into(),
            });
        }
        if let Err(what) = check_chunks(&map) {
            return Err(Ros2Error::Mcap { path, what });
        }
        let mut rec = Recording {
            path,
            map,
            channels: Vec::new(),
        };
        rec.channels = rec.read_channels()?;
        Ok(rec)
    }

    fn merr(&self, e: impl std::fmt::Display) -> Ros2Error {
        Ros2Error::Mcap {
            path: self.path.clone(),
            what: e.to_string(),
        }
    }

    /// The channels from the summary, or (a file without one, e.g. cut short) from a scan.
    fn read_channels(&self) -> Result<Vec<ChannelInfo>, Ros2Error> {
        let info = |c: &mcap::Channel, n: Option<u64>| ChannelInfo {
            id: c.id,
            topic: c.topic.clone(),
            schema: c
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default(),
            message_encoding: c.message_encoding.clone(),
            messages: n,
        };
        let summary = guarded(|| mcap::Summary::read(&self.map))
            .ok()
            .and_then(|r| r.ok())
            .flatten();
        let mut out: Vec<ChannelInfo> = match summary {
            Some(s) => s
                .channels
                .values()
                .map(|c| {
                    let n = s
                        .stats
                        .as_ref()
                        .and_then(|st| st.channel_message_counts.get(&c.id).copied());
                    info(c, n)
                })
                .collect(),
            None => {
                // No summary: a file cut short (its recorder killed), or written without one.
                // Its channels are those of the messages before the end or the first bad record.
                let mut seen: Vec<ChannelInfo> = Vec::new();
                let mut stream = mcap::MessageStream::new(&self.map).map_err(|e| self.merr(e))?;
                loop {
                    let step = match guarded(|| stream.next()) {
                        Ok(Some(r)) => r.map_err(|e| e.to_string()),
                        Ok(None) => break,
                        Err(e) => Err(e),
                    };
                    let m = match step {
                        Ok(m) => m,
                        Err(_) if !seen.is_empty() => break,
                        Err(e) => return Err(self.merr(e)),
                    };
                    match seen.iter_mut().find(|c| c.id == m.channel.id) {
                        Some(c) => *c.messages.get_or_insert(0) += 1,
                        None => seen.push(info(&m.channel, Some(1))),
                    }
                }
                seen
            }
        };
        out.sort_by_key(|c| c.id);
        Ok(out)
    }

    /// The file read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its channels, by id.
    pub fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    /// The channels, one `topic (type, N messages)` each, for error messages.
    pub fn describe_channels(&self) -> String {
        if self.channels.is_empty() {
            return "none".into();
        }
        self.channels
            .iter()
            .map(|c| {
                let n = c
                    .messages
                    .map(|n| format!(", {n} messages"))
                    .unwrap_or_default();
                let t = if c.schema.is_empty() {
                    "no schema"
                } else {
                    &c.schema
                };
                format!("{} ({t}{n})", c.topic)
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The topics that carry message type `schema`.
    pub fn topics_of(&self, schema: &str) -> Vec<&str> {
        self.channels
            .iter()
            .filter(|c| c.schema == schema)
            .map(|c| c.topic.as_str())
            .collect()
    }

    /// The topic to read for `what` of type `schema`: `chosen` if given (it must exist with that
    /// type), else the one topic of that type (`None` when there is none; an error when there are
    /// several, naming them and `option`).
    pub fn pick_topic(
        &self,
        chosen: Option<&str>,
        schema: &str,
        what: &str,
        option: &str,
    ) -> Result<Option<String>, Ros2Error> {
        let missing = |hint: String| Ros2Error::Missing {
            path: self.path.clone(),
            what: what.to_string(),
            hint,
            topics: self.describe_channels(),
        };
        if let Some(t) = chosen {
            return match self.channels.iter().find(|c| c.topic == t) {
                Some(c) if c.schema == schema => Ok(Some(t.to_string())),
                Some(c) => Err(missing(format!(
                    "{option} {t} carries {}, not {schema}",
                    c.schema
                ))),
                None => Err(missing(format!("no topic {t} ({option})"))),
            };
        }
        match self.topics_of(schema).as_slice() {
            [] => Ok(None),
            [one] => Ok(Some(one.to_string())),
            many => Err(missing(format!(
                "{} topics of {schema}: {}; choose one with {option}",
                many.len(),
                many.join(", ")
            ))),
        }
    }

    /// The error for a recording that lacks `what` (of type `schema`), listing what it has.
    pub fn missing(&self, what: &str, schema: &str) -> Ros2Error {
        Ros2Error::Missing {
            path: self.path.clone(),
            what: what.to_string(),
            hint: format!("no {schema} topic"),
            topics: self.describe_channels(),
        }
    }

    /// The messages of `topics` (all when empty) in file order, which is log-time order for a
    /// recording as rosbag2 writes it. A message that cannot be read ends the stream with its
    /// error.
    pub fn messages<'a>(
        &'a self,
        topics: &'a [&str],
    ) -> Result<impl Iterator<Item = Result<RawMessage<'a>, Ros2Error>> + 'a, Ros2Error> {
        let mut stream = mcap::MessageStream::new(&self.map).map_err(|e| self.merr(e))?;
        let mut failed = false;
        // Each step of the parser guarded: a panic on a corrupt record ends the stream with it.
        let steps = std::iter::from_fn(move || {
            if failed {
                return None;
            }
            match guarded(|| stream.next()) {
                Ok(Some(Ok(m))) => Some(Ok(m)),
                Ok(Some(Err(e))) => Some(Err(e.to_string())),
                Ok(None) => None,
                Err(e) => {
                    failed = true;
                    Some(Err(e))
                }
            }
        });
        Ok(steps.filter_map(move |m| match m {
            Ok(m) if topics.is_empty() || topics.contains(&m.channel.topic.as_str()) => {
                if m.channel.message_encoding != "cdr" {
                    return Some(Err(Ros2Error::NotCdr {
                        topic: m.channel.topic.clone(),
                        encoding: m.channel.message_encoding.clone(),
                    }));
                }
                Some(Ok(RawMessage {
                    channel: m.channel,
                    log_time_ns: m.log_time,
                    data: m.data,
                }))
            }
            Ok(_) => None,
            Err(e) => Some(Err(self.merr(e))),
        }))
    }
}
