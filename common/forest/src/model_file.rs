//! The forest file: magic, format version, a header that can be read on its own, and a checksummed
//! body. A truncated, corrupt, wrong-version or other-robot file is a clear error.
//!
//! Layout: `ARMPFRST` | version (u32 LE) | header length (u32 LE) | header (bincode) |
//! body length (u64 LE) | SHA-256 of the body | body (bincode: the trees).

use std::io::Write;
use std::path::Path;

use sha2::{Digest, Sha256};

use crate::error::ForestError;
use crate::model::{Forest, ForestHeader, Tree};

/// The first bytes of every forest file.
pub const MAGIC: &[u8; 8] = b"ARMPFRST";
/// The version this build writes (it also reads versions 1, whose header has no vote lengths,
/// 2, whose header has no position scale, 3, whose header has no vote sources, and 4, whose
/// header has no camera: that is read from the training notes, where every trained forest
/// recorded it).
pub const FORMAT_VERSION: u32 = 5;

/// The header of a version-1 file.
#[derive(serde::Deserialize)]
struct HeaderV1 {
    robot_name: String,
    robot_hash: String,
    classes: crate::model::ClassTable,
    features: crate::feature::FeatureParams,
    with_background: bool,
    training: String,
}

/// The header of a version-2 file: version 1's fields, then the vote lengths (bincode writes a
/// nested struct's fields in line, so this reads the flat layout that version 2 wrote).
#[derive(serde::Deserialize)]
struct HeaderV2 {
    v1: HeaderV1,
    vote_lengths_m: Vec<f32>,
}

impl From<HeaderV1> for HeaderV2 {
    fn from(v1: HeaderV1) -> Self {
        HeaderV2 {
            v1,
            vote_lengths_m: Vec::new(),
        }
    }
}

/// The header of a version-3 file: version 2's, then the position scale.
#[derive(serde::Deserialize)]
struct HeaderV3 {
    v2: HeaderV2,
    position_sigma_m: Option<f64>,
}

impl From<HeaderV2> for HeaderV3 {
    fn from(v2: HeaderV2) -> Self {
        HeaderV3 {
            v2,
            position_sigma_m: None,
        }
    }
}

/// The header of a version-4 file: version 3's, then the vote sources.
#[derive(serde::Deserialize)]
struct HeaderV4 {
    v3: HeaderV3,
    vote_sources: Vec<Vec<u16>>,
}

impl From<HeaderV3> for HeaderV4 {
    fn from(v3: HeaderV3) -> Self {
        HeaderV4 {
            v3,
            vote_sources: Vec::new(),
        }
    }
}

impl From<HeaderV4> for ForestHeader {
    fn from(HeaderV4 { v3, vote_sources }: HeaderV4) -> Self {
        let HeaderV3 {
            v2,
            position_sigma_m,
        } = v3;
        let HeaderV2 { v1, vote_lengths_m } = v2;
        let camera = camera_of_training(&v1.training);
        ForestHeader {
            robot_name: v1.robot_name,
            robot_hash: v1.robot_hash,
            classes: v1.classes,
            features: v1.features,
            with_background: v1.with_background,
            training: v1.training,
            vote_lengths_m,
            position_sigma_m,
            vote_sources,
            camera,
        }
    }
}

/// The training images' camera as the training notes of a forest recorded it (`None` where they
/// do not).
fn camera_of_training(training: &str) -> Option<armpose_robot::intrinsics::Intrinsics> {
    let notes: serde_json::Value = serde_json::from_str(training).ok()?;
    serde_json::from_value(notes.get("camera")?.clone()).ok()
}

/// Largest body this build will decode (bytes).
const MAX_BODY: u64 = 1 << 31;

fn config() -> impl bincode::config::Config {
    bincode::config::standard()
        .with_little_endian()
        .with_limit::<{ 1 << 31 }>()
}

/// Writes the forest (atomically: a temporary file renamed into place). Returns the file size.
pub fn save(forest: &Forest, path: &Path) -> Result<u64, ForestError> {
    let werr = |m: String| ForestError::Write {
        path: path.to_path_buf(),
        message: m,
    };
    let header =
        bincode::serde::encode_to_vec(&forest.header, config()).map_err(|e| werr(e.to_string()))?;
    let body =
        bincode::serde::encode_to_vec(&forest.trees, config()).map_err(|e| werr(e.to_string()))?;
    let mut out = Vec::with_capacity(header.len() + body.len() + 64);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    out.extend_from_slice(&header);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(&Sha256::digest(&body));
    out.extend_from_slice(&body);
    let tmp = path.with_extension("tmp-write");
    let mut f = std::fs::File::create(&tmp).map_err(|e| werr(e.to_string()))?;
    f.write_all(&out)
        .and_then(|_| f.sync_all())
        .map_err(|e| werr(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| werr(e.to_string()))?;
    Ok(out.len() as u64)
}

/// The makers of the truncated-file and corrupt-file errors that name `path`.
fn errors_for(
    path: &Path,
) -> (
    impl Fn(&str) -> ForestError + '_,
    impl Fn(String) -> ForestError + '_,
) {
    (
        move |what: &str| ForestError::Truncated {
            path: path.to_path_buf(),
            what: what.to_string(),
        },
        move |what: String| ForestError::Corrupt {
            path: path.to_path_buf(),
            what,
        },
    )
}

/// Reads magic, version and header from the start of a file's bytes (the body may be absent);
/// returns the header and the header's length in bytes.
fn parse_header(path: &Path, bytes: &[u8]) -> Result<(ForestHeader, usize), ForestError> {
    let (trunc, corrupt) = errors_for(path);
    if bytes.len() < 8 {
        return if MAGIC.starts_with(bytes) {
            Err(trunc("shorter than the magic bytes"))
        } else {
            Err(ForestError::NotAForest {
                path: path.to_path_buf(),
            })
        };
    }
    if &bytes[..8] != MAGIC {
        return Err(ForestError::NotAForest {
            path: path.to_path_buf(),
        });
    }
    let u32_at = |o: usize| {
        bytes
            .get(o..o + 4)
            .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")))
    };
    let version = u32_at(8).ok_or_else(|| trunc("no version"))?;
    if !(1..=FORMAT_VERSION).contains(&version) {
        return Err(ForestError::Version {
            path: path.to_path_buf(),
            found: version,
            expected: FORMAT_VERSION,
        });
    }
    let hlen = u32_at(12).ok_or_else(|| trunc("no header length"))? as usize;
    let hbytes = bytes
        .get(16..16 + hlen)
        .ok_or_else(|| trunc("header cut short"))?;
    let decode_err = |e: bincode::error::DecodeError| corrupt(format!("header: {e}"));
    let (header, used): (ForestHeader, usize) = match version {
        1 => {
            let (h, used): (HeaderV1, usize) =
                bincode::serde::decode_from_slice(hbytes, config()).map_err(decode_err)?;
            (
                HeaderV4::from(HeaderV3::from(HeaderV2::from(h))).into(),
                used,
            )
        }
        2 => {
            let (h, used): (HeaderV2, usize) =
                bincode::serde::decode_from_slice(hbytes, config()).map_err(decode_err)?;
            (HeaderV4::from(HeaderV3::from(h)).into(), used)
        }
        3 => {
            let (h, used): (HeaderV3, usize) =
                bincode::serde::decode_from_slice(hbytes, config()).map_err(decode_err)?;
            (HeaderV4::from(h).into(), used)
        }
        4 => {
            let (h, used): (HeaderV4, usize) =
                bincode::serde::decode_from_slice(hbytes, config()).map_err(decode_err)?;
            (h.into(), used)
        }
        _ => bincode::serde::decode_from_slice(hbytes, config()).map_err(decode_err)?,
    };
    if used != hlen {
        return Err(corrupt("header length does not match its content".into()));
    }
    Ok((header, hlen))
}

/// Splits a file's bytes into the header and the body, checking magic, version and lengths.
fn parse<'a>(
    path: &Path,
    bytes: &'a [u8],
) -> Result<(ForestHeader, &'a [u8], &'a [u8]), ForestError> {
    let (trunc, corrupt) = errors_for(path);
    let (header, hlen) = parse_header(path, bytes)?;
    let o = 16 + hlen;
    let blen = bytes
        .get(o..o + 8)
        .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
        .ok_or_else(|| trunc("no body length"))?;
    if blen > MAX_BODY {
        return Err(corrupt(format!("body length {blen} is implausible")));
    }
    let sum = bytes
        .get(o + 8..o + 40)
        .ok_or_else(|| trunc("no checksum"))?;
    let body = bytes
        .get(o + 40..o + 40 + blen as usize)
        .ok_or_else(|| trunc(&format!("body of {blen} bytes cut short")))?;
    if bytes.len() > o + 40 + blen as usize {
        return Err(corrupt("trailing bytes after the body".into()));
    }
    Ok((header, sum, body))
}

fn read(path: &Path) -> Result<Vec<u8>, ForestError> {
    std::fs::read(path).map_err(|source| ForestError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads only the header (robot, classes, parameters), not the trees: the file's first bytes.
pub fn read_header(path: &Path) -> Result<ForestHeader, ForestError> {
    use std::io::Read;
    let io = |source| ForestError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    Read::by_ref(&mut f)
        .take(16)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() == 16 && &bytes[..8] == MAGIC {
        let hlen = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes"));
        f.take(u64::from(hlen))
            .read_to_end(&mut bytes)
            .map_err(io)?;
    }
    parse_header(path, &bytes).map(|(h, _)| h)
}

/// The header of a forest file's bytes (for example one compiled into a binary), without
/// decoding the trees; `path` names it in errors.
pub fn decode_header(bytes: &[u8], path: &Path) -> Result<ForestHeader, ForestError> {
    parse_header(path, bytes).map(|(h, _)| h)
}

/// Reads and checks a whole forest.
pub fn load(path: &Path) -> Result<Forest, ForestError> {
    decode(&read(path)?, path)
}

/// Decodes and checks a forest from the bytes of a forest file; `path` names it in errors.
pub fn decode(bytes: &[u8], path: &Path) -> Result<Forest, ForestError> {
    decode_with(bytes, path, true)
}

/// [`decode`] for the bytes of a forest compiled into the executable, whose image the loader
/// brought in: every check but the trees' checksum, which costs more than the rest of the start
/// (SHA-256 of 23 MB: about 290 ms on this project's slower VM, which lacks SHA instructions, of a
/// classify stage's 560 ms to its first frame) and would find damage only of the executable
/// itself. A test checks the sum of the file that is compiled in.
pub fn decode_embedded(bytes: &[u8], path: &Path) -> Result<Forest, ForestError> {
    decode_with(bytes, path, false)
}

fn decode_with(bytes: &[u8], path: &Path, check_sum: bool) -> Result<Forest, ForestError> {
    let (header, sum, body) = parse(path, bytes)?;
    let (_, corrupt) = errors_for(path);
    if check_sum && Sha256::digest(body).as_slice() != sum {
        return Err(corrupt("checksum mismatch: the trees are damaged".into()));
    }
    let (trees, used): (Vec<Tree>, usize) = bincode::serde::decode_from_slice(body, config())
        .map_err(|e| corrupt(format!("trees: {e}")))?;
    if used != body.len() {
        return Err(corrupt("body length does not match its content".into()));
    }
    let forest = Forest { header, trees };
    forest.validate().map_err(corrupt)?;
    Ok(forest)
}

/// Reads a forest and checks that it was trained for this robot (name and table hash).
pub fn load_for_robot(path: &Path, name: &str, hash: &str) -> Result<Forest, ForestError> {
    let forest = load(path)?;
    if forest.header.robot_name != name || !forest.header.robot_hash.eq_ignore_ascii_case(hash) {
        return Err(ForestError::WrongRobot {
            path: path.to_path_buf(),
            found: crate::error::robot_label(&forest.header.robot_name, &forest.header.robot_hash),
            expected: crate::error::robot_label(name, hash),
        });
    }
    Ok(forest)
}
