//! Writing a dataset: PNG-encode frames (in parallel if wanted), then append them in order.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::DatasetError;
use crate::frame::{FrameLine, FrameRecord, depth_rel_path, first_non_finite, labels_rel_path};
use crate::manifest::{FORMAT, FORMAT_VERSION, Manifest};
use crate::png_io::encode_gray;
use crate::{DEPTH_DIR, FRAMES_FILE, LABELS_DIR, MANIFEST_FILE};

/// A frame's PNG-encoded images, made by [`encode_frame`] and consumed by [`DatasetWriter::write_frame`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EncodedFrame {
    width: u32,
    height: u32,
    depth_png: Vec<u8>,
    labels_png: Option<Vec<u8>>,
}

impl EncodedFrame {
    /// Image width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Image height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// The depth image as PNG bytes.
    pub fn depth_png(&self) -> &[u8] {
        &self.depth_png
    }
    /// The label image as PNG bytes, if labels were given.
    pub fn labels_png(&self) -> Option<&[u8]> {
        self.labels_png.as_deref()
    }
}

/// PNG-encodes a frame's depth (millimetres, 16-bit gray) and labels (8-bit gray); pure, so callable in parallel.
pub fn encode_frame(
    width: u32,
    height: u32,
    depth_mm: &[u16],
    labels: Option<&[u8]>,
) -> Result<EncodedFrame, DatasetError> {
    let expected = u64::from(width) * u64::from(height);
    let check = |what: &'static str, got: usize| {
        if u64::try_from(got).ok() == Some(expected) {
            Ok(())
        } else {
            Err(DatasetError::PixelCount {
                what,
                width,
                height,
                expected,
                got,
            })
        }
    };
    check("depth", depth_mm.len())?;
    if let Some(l) = labels {
        check("labels", l.len())?;
    }
    let bytes: Vec<u8> = depth_mm.iter().flat_map(|v| v.to_be_bytes()).collect();
    let depth_png = encode_gray("depth", width, height, png::BitDepth::Sixteen, &bytes)?;
    let labels_png = labels
        .map(|l| encode_gray("labels", width, height, png::BitDepth::Eight, l))
        .transpose()?;
    Ok(EncodedFrame {
        width,
        height,
        depth_png,
        labels_png,
    })
}

/// Writes a dataset directory frame by frame; [`finish`](DatasetWriter::finish) writes the manifest last.
///
/// A writer dropped without `finish` leaves no manifest.json, so the partial dataset cannot be opened.
#[derive(Debug)]
pub struct DatasetWriter {
    dir: PathBuf,
    frames_path: PathBuf,
    manifest: Manifest,
    frames: BufWriter<File>,
    next_seq: u64,
}

impl DatasetWriter {
    /// Starts a dataset in `dir` (created if needed); fails if `dir` already holds manifest.json or frames.jsonl.
    pub fn create(dir: &Path, manifest: Manifest) -> Result<DatasetWriter, DatasetError> {
        for name in [MANIFEST_FILE, FRAMES_FILE] {
            let p = dir.join(name);
            if fs::symlink_metadata(&p).is_ok() {
                return Err(DatasetError::AlreadyExists {
                    path: dir.to_path_buf(),
                    found: name,
                });
            }
        }
        Self::start(dir, manifest)
    }

    /// Like [`create`](DatasetWriter::create), but first removes an old dataset's depth/, labels/,
    /// frames.jsonl and manifest.json (nothing else).
    pub fn create_overwrite(dir: &Path, manifest: Manifest) -> Result<DatasetWriter, DatasetError> {
        check_manifest(dir, &manifest)?;
        for name in [DEPTH_DIR, LABELS_DIR] {
            let p = dir.join(name);
            match fs::remove_dir_all(&p) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(DatasetError::io(p, e));
                }
                _ => {}
            }
        }
        for name in [FRAMES_FILE, MANIFEST_FILE] {
            let p = dir.join(name);
            match fs::remove_file(&p) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(DatasetError::io(p, e));
                }
                _ => {}
            }
        }
        Self::start(dir, manifest)
    }

    /// Creates the directories and frames.jsonl.
    fn start(dir: &Path, mut manifest: Manifest) -> Result<DatasetWriter, DatasetError> {
        check_manifest(dir, &manifest)?;
        manifest.frame_count = 0;
        fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
        let depth = dir.join(DEPTH_DIR);
        fs::create_dir_all(&depth).map_err(|e| DatasetError::io(&depth, e))?;
        if manifest.has_labels {
            let labels = dir.join(LABELS_DIR);
            fs::create_dir_all(&labels).map_err(|e| DatasetError::io(&labels, e))?;
        }
        let frames_path = dir.join(FRAMES_FILE);
        let file = File::create_new(&frames_path).map_err(|e| DatasetError::io(&frames_path, e))?;
        Ok(DatasetWriter {
            dir: dir.to_path_buf(),
            frames_path,
            manifest,
            frames: BufWriter::new(file),
            next_seq: 0,
        })
    }

    /// The dataset directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest as it will be written (frame_count is set by `finish`).
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The seq the next `write_frame` must carry (= frames written so far).
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Writes the frame's PNG files and appends its line to frames.jsonl; checks seq order,
    /// labels/truth presence against the manifest, image size and that every number is finite.
    pub fn write_frame(
        &mut self,
        record: FrameRecord,
        encoded: &EncodedFrame,
    ) -> Result<(), DatasetError> {
        let seq = record.seq;
        if seq != self.next_seq {
            return Err(DatasetError::WriteSeq {
                path: self.frames_path.clone(),
                expected: self.next_seq,
                found: seq,
            });
        }
        let invalid = |message: &str| DatasetError::InvalidFrame {
            path: self.frames_path.clone(),
            seq,
            message: message.to_string(),
        };
        match (self.manifest.has_labels, encoded.labels_png.is_some()) {
            (true, false) => {
                return Err(invalid(
                    "no label image, but the manifest has has_labels = true",
                ));
            }
            (false, true) => {
                return Err(invalid(
                    "a label image, but the manifest has has_labels = false",
                ));
            }
            _ => {}
        }
        match (self.manifest.has_truth, record.truth.is_some()) {
            (true, false) => {
                return Err(invalid("no truth, but the manifest has has_truth = true"));
            }
            (false, true) => {
                return Err(invalid(
                    "truth given, but the manifest has has_truth = false",
                ));
            }
            _ => {}
        }
        let depth_rel = depth_rel_path(seq);
        let cam = &self.manifest.camera;
        if (encoded.width, encoded.height) != (cam.width, cam.height) {
            return Err(DatasetError::ImageSize {
                path: self.dir.join(&depth_rel),
                width: cam.width,
                height: cam.height,
                found_width: encoded.width,
                found_height: encoded.height,
            });
        }
        if let Some((what, value)) = first_non_finite(&record) {
            return Err(DatasetError::NonFinite {
                path: self.frames_path.clone(),
                seq,
                what,
                value,
            });
        }

        let depth_path = self.dir.join(&depth_rel);
        fs::write(&depth_path, &encoded.depth_png).map_err(|e| DatasetError::io(&depth_path, e))?;
        let labels_rel = match &encoded.labels_png {
            Some(png) => {
                let rel = labels_rel_path(seq);
                let p = self.dir.join(&rel);
                fs::write(&p, png).map_err(|e| DatasetError::io(&p, e))?;
                Some(rel)
            }
            None => None,
        };
        let FrameRecord {
            seq,
            timestamp_s,
            encoders,
            camera_pose,
            truth,
        } = record;
        let line = FrameLine {
            seq,
            timestamp_s,
            depth: depth_rel,
            labels: labels_rel,
            encoders,
            camera_pose,
            truth,
        };
        let io = |e: std::io::Error| DatasetError::io(&self.frames_path, e);
        serde_json::to_writer(&mut self.frames, &line).map_err(|e| io(e.into()))?;
        self.frames.write_all(b"\n").map_err(io)?;
        self.next_seq += 1;
        Ok(())
    }

    /// Flushes frames.jsonl, then writes manifest.json (with the final frame_count) via a temporary
    /// file and a rename; returns the dataset directory.
    pub fn finish(self) -> Result<PathBuf, DatasetError> {
        let DatasetWriter {
            dir,
            frames_path,
            mut manifest,
            frames,
            next_seq,
        } = self;
        let file = frames
            .into_inner()
            .map_err(|e| DatasetError::io(&frames_path, e.into_error()))?;
        file.sync_all()
            .map_err(|e| DatasetError::io(&frames_path, e))?;
        drop(file);

        manifest.frame_count = next_seq;
        let manifest_path = dir.join(MANIFEST_FILE);
        let tmp_path = dir.join(format!("{MANIFEST_FILE}.tmp"));
        let mut text = serde_json::to_string_pretty(&manifest)
            .map_err(|e| DatasetError::io(&manifest_path, e.into()))?;
        text.push('\n');
        let mut tmp = File::create(&tmp_path).map_err(|e| DatasetError::io(&tmp_path, e))?;
        tmp.write_all(text.as_bytes())
            .map_err(|e| DatasetError::io(&tmp_path, e))?;
        tmp.sync_all().map_err(|e| DatasetError::io(&tmp_path, e))?;
        drop(tmp);
        fs::rename(&tmp_path, &manifest_path).map_err(|e| DatasetError::io(&manifest_path, e))?;
        Ok(dir)
    }
}

/// Checks a manifest handed to the writer.
fn check_manifest(dir: &Path, m: &Manifest) -> Result<(), DatasetError> {
    let path = dir.join(MANIFEST_FILE);
    if m.format != FORMAT {
        return Err(DatasetError::WrongFormat {
            path,
            found: m.format.clone(),
        });
    }
    if m.format_version != FORMAT_VERSION {
        return Err(DatasetError::InvalidManifest {
            path,
            message: format!(
                "format_version is {}, this build writes version {FORMAT_VERSION}",
                m.format_version
            ),
        });
    }
    m.validate()
        .map_err(|message| DatasetError::InvalidManifest { path, message })
}
