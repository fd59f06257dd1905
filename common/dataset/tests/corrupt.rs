//! Every kind of damage gives its own error, naming the file; a bad frame does not spoil the others.

mod common;

use std::fs;
use std::path::{Path, PathBuf};

use armpose_dataset::{Dataset, DatasetError, encode_frame};
use common::*;

/// A fresh good 3-frame dataset in a temp dir.
fn good() -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    write_dataset(&dir, &make_frames(3));
    (tmp, dir)
}

fn assert_names(err: &DatasetError, file: &Path) {
    let msg = err.to_string();
    assert!(
        msg.contains(&file.display().to_string()),
        "message {msg:?} does not name {}",
        file.display()
    );
}

fn edit_lines(dir: &Path, f: impl FnOnce(&mut Vec<String>)) {
    let p = dir.join("frames.jsonl");
    let mut lines: Vec<String> = fs::read_to_string(&p)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    f(&mut lines);
    fs::write(&p, lines.join("\n") + "\n").unwrap();
}

#[test]
fn truncated_depth_png_fails_only_that_frame() {
    let (_tmp, dir) = good();
    let bad = dir.join("depth/000001.png");
    let bytes = fs::read(&bad).unwrap();
    fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();

    let ds = Dataset::open(&dir).expect("open does not decode images");
    let err = ds.frame(1).unwrap_err();
    assert!(matches!(err, DatasetError::CorruptPng { .. }), "{err:?}");
    assert_names(&err, &bad);
    let frames = make_frames(3);
    for i in [0, 2] {
        assert_eq!(ds.frame(i).expect("good frame").depth_mm, frames[i].depth);
    }
}

#[test]
fn garbage_png_is_corrupt() {
    let (_tmp, dir) = good();
    let bad = dir.join("labels/000000.png");
    fs::write(&bad, b"not a png at all").unwrap();
    let err = Dataset::open(&dir).unwrap().frame(0).unwrap_err();
    assert!(matches!(err, DatasetError::CorruptPng { .. }), "{err:?}");
    assert_names(&err, &bad);
    fs::write(&bad, b"").unwrap();
    let err = Dataset::open(&dir).unwrap().frame(0).unwrap_err();
    assert!(matches!(err, DatasetError::CorruptPng { .. }), "{err:?}");
}

#[test]
fn label_png_of_wrong_size() {
    let (_tmp, dir) = good();
    let bad = dir.join("labels/000002.png");
    let small = encode_frame(32, 24, &vec![0; 32 * 24], Some(&vec![1; 32 * 24])).unwrap();
    fs::write(&bad, small.labels_png().unwrap()).unwrap();
    let ds = Dataset::open(&dir).unwrap();
    let err = ds.frame(2).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::ImageSize {
                width: W,
                height: H,
                found_width: 32,
                found_height: 24,
                ..
            }
        ),
        "{err:?}"
    );
    assert_names(&err, &bad);
    assert!(ds.frame(1).is_ok());
}

#[test]
fn wrong_bit_depth_or_colour_type() {
    let (_tmp, dir) = good();
    // An 8-bit PNG where 16-bit depth belongs.
    let f = make_frames(1).remove(0);
    let enc = encode_frame(W, H, &f.depth, Some(&f.labels)).unwrap();
    let depth0 = dir.join("depth/000000.png");
    fs::write(&depth0, enc.labels_png().unwrap()).unwrap();
    // A 16-bit PNG where 8-bit labels belong.
    let labels1 = dir.join("labels/000001.png");
    fs::write(&labels1, enc.depth_png()).unwrap();

    let ds = Dataset::open(&dir).unwrap();
    let err = ds.frame(0).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::PngFormat {
                expected: "16-bit grayscale",
                ..
            }
        ),
        "{err:?}"
    );
    assert_names(&err, &depth0);
    let err = ds.frame(1).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::PngFormat {
                expected: "8-bit grayscale",
                ..
            }
        ),
        "{err:?}"
    );
    assert_names(&err, &labels1);
}

#[test]
fn label_value_beyond_the_parts() {
    let (_tmp, dir) = good();
    let bad = dir.join("labels/000000.png");
    let mut labels = vec![1u8; N];
    labels[W as usize * 2 + 5] = 3 + PARTS.len() as u8; // one past the last part
    fs::write(
        &bad,
        encode_frame(W, H, &vec![0; N], Some(&labels))
            .unwrap()
            .labels_png()
            .unwrap(),
    )
    .unwrap();
    let err = Dataset::open(&dir).unwrap().frame(0).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::LabelValue {
                value: 6,
                x: 5,
                y: 2,
                ..
            }
        ),
        "{err:?}"
    );
    assert_names(&err, &bad);
}

#[test]
fn deleted_depth_file() {
    let (_tmp, dir) = good();
    let gone = dir.join("depth/000001.png");
    fs::remove_file(&gone).unwrap();
    let err = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(err, DatasetError::MissingFile { line: 2, .. }),
        "{err:?}"
    );
    assert_names(&err, &gone);
}

#[test]
fn file_deleted_after_open() {
    let (_tmp, dir) = good();
    let ds = Dataset::open(&dir).unwrap();
    let gone = dir.join("labels/000000.png");
    fs::remove_file(&gone).unwrap();
    let err = ds.frame(0).unwrap_err();
    assert!(matches!(err, DatasetError::MissingFile { .. }), "{err:?}");
    assert_names(&err, &gone);
    assert!(ds.frame(1).is_ok());
}

#[test]
fn missing_last_line_is_a_frame_count_mismatch() {
    let (_tmp, dir) = good();
    edit_lines(&dir, |l| {
        l.pop();
    });
    let err = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::MissingFrame {
                seq: 2,
                frame_count: 3,
                ..
            }
        ),
        "{err:?}"
    );
    assert_names(&err, &dir.join("frames.jsonl"));
    assert!(err.to_string().contains("frame 2 is missing"), "{err}");
}

#[test]
fn missing_middle_line_names_the_gap() {
    let (_tmp, dir) = good();
    edit_lines(&dir, |l| {
        l.remove(1);
    });
    let err = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(err, DatasetError::MissingFrame { seq: 1, .. }),
        "{err:?}"
    );
    assert_names(&err, &dir.join("frames.jsonl"));
}

#[test]
fn repeated_and_extra_lines() {
    let (_tmp, dir) = good();
    edit_lines(&dir, |l| {
        let dup = l[1].clone();
        l.insert(2, dup);
    });
    let err = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::SeqOutOfOrder {
                line: 3,
                expected: 2,
                found: 1,
                ..
            }
        ),
        "{err:?}"
    );

    let (_tmp2, dir2) = good();
    let m = dir2.join("manifest.json");
    let text = fs::read_to_string(&m)
        .unwrap()
        .replace("\"frame_count\": 3", "\"frame_count\": 2");
    fs::write(&m, text).unwrap();
    let err = Dataset::open(&dir2).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::ExtraFrames {
                lines: 3,
                frame_count: 2,
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn other_robot() {
    let (_tmp, dir) = good();
    let ds = Dataset::open(&dir).unwrap();
    let err = ds.check_robot("dual_wam", &"99ff".repeat(16)).unwrap_err();
    assert!(matches!(err, DatasetError::WrongRobot { .. }), "{err:?}");
    assert_names(&err, &dir.join("manifest.json"));
    let msg = err.to_string();
    assert!(
        msg.ends_with("manifest.json: dataset was made for robot 'panda' (table hash 1234abcd…), not 'dual_wam' (99ff99ff…)"),
        "{msg}"
    );
    // Same name, different table.
    let err = ds.check_robot("panda", &"0".repeat(64)).unwrap_err();
    assert!(
        err.to_string().contains("different joint/part table"),
        "{err}"
    );
}

#[test]
fn newer_format_version() {
    let (_tmp, dir) = good();
    let m = dir.join("manifest.json");
    let text = fs::read_to_string(&m)
        .unwrap()
        .replace("\"format_version\": 1", "\"format_version\": 99");
    fs::write(&m, text).unwrap();
    let err = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::NewerVersion {
                found: 99,
                supported: 1,
                ..
            }
        ),
        "{err:?}"
    );
    assert_names(&err, &m);
    let msg = err.to_string();
    assert!(msg.contains("99") && msg.contains("version 1"), "{msg}");
}

#[test]
fn broken_manifests() {
    let (_tmp, dir) = good();
    let m = dir.join("manifest.json");
    let orig = fs::read_to_string(&m).unwrap();

    fs::write(
        &m,
        orig.replace("\"armpose-dataset\"", "\"something-else\""),
    )
    .unwrap();
    let err = Dataset::open(&dir).unwrap_err();
    assert!(matches!(err, DatasetError::WrongFormat { .. }), "{err:?}");
    assert_names(&err, &m);

    fs::write(&m, &orig[..orig.len() / 2]).unwrap();
    let err = Dataset::open(&dir).unwrap_err();
    assert!(matches!(err, DatasetError::ManifestParse { .. }), "{err:?}");
    assert_names(&err, &m);

    fs::write(&m, orig.replace("\"width\": 64", "\"width\": 0")).unwrap();
    let err = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(err, DatasetError::InvalidManifest { .. }),
        "{err:?}"
    );

    fs::remove_file(&m).unwrap();
    let err = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(err, DatasetError::MissingManifest { .. }),
        "{err:?}"
    );
    assert_names(&err, &m);
}

#[test]
fn malformed_json_line_names_the_line() {
    let (_tmp, dir) = good();
    edit_lines(&dir, |l| {
        let n = l[1].len() - 10;
        l[1].truncate(n);
    });
    let err = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(err, DatasetError::BadLine { line: 2, .. }),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains(&format!("{}:2:", dir.join("frames.jsonl").display())),
        "{msg}"
    );
    assert!(
        !msg.contains("at line 1"),
        "serde's own location is folded in: {msg}"
    );

    edit_lines(&dir, |l| l[1] = r#"{"seq": 1}"#.to_string());
    let err = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(err, DatasetError::BadLine { line: 2, .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("missing field"), "{err}");
}

#[test]
fn unsafe_and_inconsistent_lines() {
    let (_tmp, dir) = good();
    edit_lines(&dir, |l| {
        l[0] = l[0].replace("depth/000000.png", "../../etc/passwd")
    });
    let err = Dataset::open(&dir).unwrap_err();
    assert!(
        matches!(err, DatasetError::InvalidLine { line: 1, .. }),
        "{err:?}"
    );

    let (_tmp2, dir2) = good();
    edit_lines(&dir2, |l| {
        l[2] = l[2].replace(r#","labels":"labels/000002.png""#, "")
    });
    let err = Dataset::open(&dir2).unwrap_err();
    assert!(
        matches!(err, DatasetError::InvalidLine { line: 3, .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("has_labels"), "{err}");
}
