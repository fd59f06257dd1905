//! Reading a dataset: open checks the manifest and the frame index; frames decode one at a time.

use std::fs;
use std::io::{BufRead, BufReader};
use std::path::{Component, Path, PathBuf};

use crate::error::DatasetError;
use crate::frame::{Frame, FrameLine, FrameRecord};
use crate::manifest::{FORMAT, FORMAT_VERSION, Manifest};
use crate::png_io::decode_gray;
use crate::{FRAMES_FILE, MANIFEST_FILE};

/// An opened dataset: the manifest and all frame records in memory, images decoded on demand.
#[derive(Debug, Clone)]
pub struct Dataset {
    dir: PathBuf,
    manifest: Manifest,
    records: Vec<FrameRecord>,
    files: Vec<FrameFiles>,
}

/// Where a frame's images are, and which frames.jsonl line named them.
#[derive(Debug, Clone)]
struct FrameFiles {
    line: u64,
    depth: PathBuf,
    labels: Option<PathBuf>,
}

impl Dataset {
    /// Opens the dataset in `dir`: checks manifest.json and frames.jsonl and that every image file exists.
    pub fn open(dir: impl AsRef<Path>) -> Result<Dataset, DatasetError> {
        let dir = dir.as_ref().to_path_buf();
        let manifest = read_manifest(&dir.join(MANIFEST_FILE))?;
        let (records, files) = read_frames(&dir, &manifest)?;
        Ok(Dataset {
            dir,
            manifest,
            records,
            files,
        })
    }

    /// The dataset's header.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.records.len()
    }

    /// Whether the dataset has no frames.
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// All frame records, in seq order (index = seq).
    pub fn records(&self) -> &[FrameRecord] {
        &self.records
    }

    /// The dataset directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The depth image path of frame `i`, if it exists.
    pub fn depth_path(&self, i: usize) -> Option<&Path> {
        self.files.get(i).map(|f| f.depth.as_path())
    }

    /// The label image path of frame `i`, if the frame exists and has labels.
    pub fn labels_path(&self, i: usize) -> Option<&Path> {
        self.files.get(i).and_then(|f| f.labels.as_deref())
    }

    /// Reads and decodes frame `i`; an error names the bad file and leaves the other frames readable.
    pub fn frame(&self, i: usize) -> Result<Frame, DatasetError> {
        let (Some(record), Some(files)) = (self.records.get(i), self.files.get(i)) else {
            return Err(DatasetError::FrameIndex {
                dir: self.dir.clone(),
                index: i,
                len: self.len(),
            });
        };
        let cam = &self.manifest.camera;
        let bytes = self.read_image(&files.depth, files.line)?;
        let raw = decode_gray(
            &files.depth,
            &bytes,
            png::BitDepth::Sixteen,
            "16-bit grayscale",
            cam.width,
            cam.height,
        )?;
        let depth_mm = raw
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect();
        let labels = match &files.labels {
            Some(path) => {
                let bytes = self.read_image(path, files.line)?;
                let labels = decode_gray(
                    path,
                    &bytes,
                    png::BitDepth::Eight,
                    "8-bit grayscale",
                    cam.width,
                    cam.height,
                )?;
                self.check_labels(path, &labels)?;
                Some(labels)
            }
            None => None,
        };
        Ok(Frame {
            record: record.clone(),
            depth_mm,
            labels,
        })
    }

    /// Fails unless the dataset was made for robot `name` with joint/part table hash `hash`.
    pub fn check_robot(&self, name: &str, hash: &str) -> Result<(), DatasetError> {
        let r = &self.manifest.robot;
        if r.name == name && r.hash.eq_ignore_ascii_case(hash) {
            return Ok(());
        }
        Err(DatasetError::WrongRobot {
            path: self.dir.join(MANIFEST_FILE),
            found_name: r.name.clone(),
            found_hash: r.hash.clone(),
            expected_name: name.to_string(),
            expected_hash: hash.to_string(),
        })
    }

    /// Reads an image file; a vanished file is `MissingFile`.
    fn read_image(&self, path: &Path, line: u64) -> Result<Vec<u8>, DatasetError> {
        fs::read(path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => DatasetError::MissingFile {
                path: path.to_path_buf(),
                listed_in: self.dir.join(FRAMES_FILE),
                line,
            },
            _ => DatasetError::io(path, e),
        })
    }

    /// Fails on a label value that names no part.
    fn check_labels(&self, path: &Path, labels: &[u8]) -> Result<(), DatasetError> {
        let max = self.manifest.max_label();
        let Some(pos) = labels.iter().position(|&v| usize::from(v) > max) else {
            return Ok(());
        };
        let w = self.manifest.camera.width as usize;
        Err(DatasetError::LabelValue {
            path: path.to_path_buf(),
            value: labels[pos],
            x: (pos % w) as u32,
            y: (pos / w) as u32,
            parts: self.manifest.label_names.len(),
            max,
        })
    }
}

/// Reads and checks manifest.json: format and version first, then the typed fields, then their values.
fn read_manifest(path: &Path) -> Result<Manifest, DatasetError> {
    let text = fs::read_to_string(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => DatasetError::MissingManifest {
            path: path.to_path_buf(),
        },
        _ => DatasetError::io(path, e),
    })?;
    let parse_err = |source| DatasetError::ManifestParse {
        path: path.to_path_buf(),
        source,
    };
    let value: serde_json::Value = serde_json::from_str(&text).map_err(parse_err)?;
    match value.get("format").and_then(|f| f.as_str()) {
        Some(FORMAT) => {}
        Some(other) => {
            return Err(DatasetError::WrongFormat {
                path: path.to_path_buf(),
                found: other.to_string(),
            });
        }
        None => {
            return Err(DatasetError::WrongFormat {
                path: path.to_path_buf(),
                found: value
                    .get("format")
                    .map_or_else(|| "missing".to_string(), |f| f.to_string()),
            });
        }
    }
    let version = value
        .get("format_version")
        .and_then(|v| v.as_u64())
        .unwrap_or(0);
    if version > u64::from(FORMAT_VERSION) {
        return Err(DatasetError::NewerVersion {
            path: path.to_path_buf(),
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    if version != u64::from(FORMAT_VERSION) {
        return Err(DatasetError::UnsupportedVersion {
            path: path.to_path_buf(),
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let manifest: Manifest = serde_json::from_value(value).map_err(parse_err)?;
    manifest
        .validate()
        .map_err(|message| DatasetError::InvalidManifest {
            path: path.to_path_buf(),
            message,
        })?;
    Ok(manifest)
}

/// Reads frames.jsonl: every line parses, seq runs 0..frame_count, every named file exists.
fn read_frames(
    dir: &Path,
    manifest: &Manifest,
) -> Result<(Vec<FrameRecord>, Vec<FrameFiles>), DatasetError> {
    let path = dir.join(FRAMES_FILE);
    let file = fs::File::open(&path).map_err(|e| DatasetError::io(&path, e))?;
    let mut records = Vec::new();
    let mut files = Vec::new();
    let mut buf = Vec::new();
    let mut reader = BufReader::new(file);
    let mut line_no = 0u64;
    loop {
        buf.clear();
        let n = reader
            .read_until(b'\n', &mut buf)
            .map_err(|e| DatasetError::io(&path, e))?;
        if n == 0 {
            break;
        }
        line_no += 1;
        if buf.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        let line: FrameLine =
            serde_json::from_slice(&buf).map_err(|e| bad_line(&path, line_no, &e))?;
        let invalid = |message: String| DatasetError::InvalidLine {
            path: path.clone(),
            line: line_no,
            message,
        };
        let (record, depth_rel, labels_rel) = line.into_parts();

        let expected = records.len() as u64;
        if record.seq != expected {
            if record.seq < expected {
                return Err(DatasetError::SeqOutOfOrder {
                    path,
                    line: line_no,
                    expected,
                    found: record.seq,
                });
            }
            return Err(DatasetError::MissingFrame {
                path,
                seq: expected,
                frame_count: manifest.frame_count,
            });
        }
        if expected >= manifest.frame_count {
            return Err(DatasetError::ExtraFrames {
                path,
                lines: count_frames_from(&mut reader, expected + 1),
                frame_count: manifest.frame_count,
            });
        }
        match (manifest.has_labels, &labels_rel) {
            (true, None) => {
                return Err(invalid(
                    "no \"labels\" image, but the manifest has has_labels = true".into(),
                ));
            }
            (false, Some(_)) => {
                return Err(invalid(
                    "a \"labels\" image, but the manifest has has_labels = false".into(),
                ));
            }
            _ => {}
        }
        match (manifest.has_truth, &record.truth) {
            (true, None) => {
                return Err(invalid(
                    "no \"truth\", but the manifest has has_truth = true".into(),
                ));
            }
            (false, Some(_)) => {
                return Err(invalid(
                    "\"truth\" given, but the manifest has has_truth = false".into(),
                ));
            }
            _ => {}
        }
        let depth = resolve(dir, &depth_rel)
            .ok_or_else(|| invalid(format!("unsafe depth path {depth_rel:?}")))?;
        check_exists(&depth, &path, line_no)?;
        let labels = match labels_rel {
            Some(rel) => {
                let p = resolve(dir, &rel)
                    .ok_or_else(|| invalid(format!("unsafe labels path {rel:?}")))?;
                check_exists(&p, &path, line_no)?;
                Some(p)
            }
            None => None,
        };
        records.push(record);
        files.push(FrameFiles {
            line: line_no,
            depth,
            labels,
        });
    }
    let found = records.len() as u64;
    if found < manifest.frame_count {
        return Err(DatasetError::MissingFrame {
            path,
            seq: found,
            frame_count: manifest.frame_count,
        });
    }
    Ok((records, files))
}

/// `already` plus the number of non-blank lines left in `reader` (best effort, for the message).
fn count_frames_from(reader: &mut impl BufRead, already: u64) -> u64 {
    let mut n = already;
    let mut buf = Vec::new();
    loop {
        buf.clear();
        match reader.read_until(b'\n', &mut buf) {
            Ok(0) | Err(_) => return n,
            Ok(_) if buf.iter().all(u8::is_ascii_whitespace) => {}
            Ok(_) => n += 1,
        }
    }
}

/// A frames.jsonl parse error, with serde_json's own "at line 1 column N" moved into the location.
fn bad_line(path: &Path, line: u64, e: &serde_json::Error) -> DatasetError {
    let full = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    let message = full.strip_suffix(&suffix).unwrap_or(&full).to_string();
    DatasetError::BadLine {
        path: path.to_path_buf(),
        line,
        column: e.column() as u64,
        message,
    }
}

/// Joins a relative path from frames.jsonl to the dataset directory; `None` if it is absolute or climbs out.
fn resolve(dir: &Path, rel: &str) -> Option<PathBuf> {
    let p = Path::new(rel);
    let safe = !rel.is_empty()
        && p.components()
            .all(|c| matches!(c, Component::Normal(_) | Component::CurDir));
    safe.then(|| dir.join(p))
}

/// Fails with `MissingFile` unless `file` is an existing regular file.
fn check_exists(file: &Path, listed_in: &Path, line: u64) -> Result<(), DatasetError> {
    match fs::metadata(file) {
        Ok(m) if m.is_file() => Ok(()),
        Ok(_) => Err(DatasetError::InvalidLine {
            path: listed_in.to_path_buf(),
            line,
            message: format!("{} is not a regular file", file.display()),
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(DatasetError::MissingFile {
            path: file.to_path_buf(),
            listed_in: listed_in.to_path_buf(),
            line,
        }),
        Err(e) => Err(DatasetError::io(file, e)),
    }
}
