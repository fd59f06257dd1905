//! Writing then reading a dataset gives back exactly what was written, byte-identically every time.

mod common;

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use armpose_dataset::{Dataset, DatasetError, DatasetWriter, FORMAT, FORMAT_VERSION, encode_frame};
use common::*;

#[test]
fn write_then_read_back_is_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let frames = make_frames(3);
    write_dataset(&dir, &frames);

    let ds = Dataset::open(&dir).expect("open");
    assert_eq!(ds.dir(), dir.as_path());
    assert_eq!(ds.len(), 3);
    let m = ds.manifest();
    assert_eq!(m.format, FORMAT);
    assert_eq!(m.format_version, FORMAT_VERSION);
    assert_eq!(m.frame_count, 3);
    let mut expected_manifest = manifest(true, true);
    expected_manifest.frame_count = 3;
    assert_eq!(*m, expected_manifest);

    for (i, f) in frames.iter().enumerate() {
        assert_eq!(ds.records()[i], f.record);
        let got = ds.frame(i).expect("frame");
        assert_eq!(got.record, f.record);
        assert_eq!(got.depth_mm, f.depth);
        assert_eq!(got.labels.as_deref(), Some(f.labels.as_slice()));
    }
    assert!(matches!(
        ds.frame(3),
        Err(DatasetError::FrameIndex {
            index: 3,
            len: 3,
            ..
        })
    ));
    ds.check_robot("panda", &"1234abcd".repeat(8))
        .expect("same robot");
    ds.check_robot("panda", &"1234ABCD".repeat(8))
        .expect("hash compare ignores hex case");

    // The frame index names the image files with 6-digit seq.
    let index = fs::read_to_string(dir.join("frames.jsonl")).unwrap();
    let lines: Vec<&str> = index.lines().collect();
    assert_eq!(lines.len(), 3);
    assert!(
        lines[1].contains(r#""depth":"depth/000001.png""#),
        "{}",
        lines[1]
    );
    assert!(
        lines[1].contains(r#""labels":"labels/000001.png""#),
        "{}",
        lines[1]
    );
    assert!(dir.join("depth/000002.png").is_file());
    assert!(dir.join("labels/000002.png").is_file());
    assert!(!dir.join("manifest.json.tmp").exists());
}

#[test]
fn recording_without_labels_or_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rec");
    let mut m = manifest(false, false);
    m.generator = serde_json::Value::Null;
    m.seed = None;
    let frames = make_frames(2);
    let mut w = DatasetWriter::create(&dir, m).unwrap();
    for f in &frames {
        let mut r = f.record.clone();
        r.truth = None;
        r.camera_pose = None;
        w.write_frame(r, &encode_frame(W, H, &f.depth, None).unwrap())
            .unwrap();
    }
    w.finish().unwrap();
    assert!(!dir.join("labels").exists());

    let ds = Dataset::open(&dir).unwrap();
    assert!(!ds.manifest().has_labels);
    let fr = ds.frame(1).unwrap();
    assert_eq!(fr.labels, None);
    assert_eq!(fr.record.truth, None);
    assert_eq!(fr.record.camera_pose, None);
    assert_eq!(fr.depth_mm, frames[1].depth);
    let line = fs::read_to_string(dir.join("frames.jsonl")).unwrap();
    assert!(!line.contains("labels"), "{line}");
}

/// All files under `dir`, relative path -> bytes.
fn tree(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, d: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    fs::read(&p).unwrap(),
                );
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

#[test]
fn identical_input_gives_byte_identical_output() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    write_dataset(&a, &make_frames(3));
    write_dataset(&b, &make_frames(3));
    let (ta, tb) = (tree(&a), tree(&b));
    assert_eq!(ta.len(), 2 + 3 + 3, "{:?}", ta.keys().collect::<Vec<_>>());
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    for (k, v) in &ta {
        assert!(tb[k] == *v, "{} differs", k.display());
    }
}

#[test]
fn encode_frame_is_deterministic_across_threads() {
    let f = &make_frames(1)[0];
    let here = encode_frame(W, H, &f.depth, Some(&f.labels)).unwrap();
    let there = std::thread::scope(|s| {
        s.spawn(|| encode_frame(W, H, &f.depth, Some(&f.labels)).unwrap())
            .join()
            .unwrap()
    });
    assert_eq!(here, there);
    assert_eq!((here.width(), here.height()), (W, H));
    assert!(here.labels_png().is_some());
}

#[test]
fn existing_dataset_is_refused_unless_overwriting() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    write_dataset(&dir, &make_frames(3));
    fs::write(dir.join("notes.txt"), "keep me").unwrap();

    let err = DatasetWriter::create(&dir, manifest(true, true)).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::AlreadyExists {
                found: "manifest.json",
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("--overwrite"), "{err}");

    // A partial dataset (frames.jsonl, no manifest) is refused too.
    fs::remove_file(dir.join("manifest.json")).unwrap();
    let err = DatasetWriter::create(&dir, manifest(true, true)).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::AlreadyExists {
                found: "frames.jsonl",
                ..
            }
        ),
        "{err}"
    );

    // Overwrite with a 1-frame dataset without labels: old images are gone, other files stay.
    let f = &make_frames(1)[0];
    let mut w = DatasetWriter::create_overwrite(&dir, manifest(false, true)).unwrap();
    w.write_frame(
        f.record.clone(),
        &encode_frame(W, H, &f.depth, None).unwrap(),
    )
    .unwrap();
    w.finish().unwrap();
    assert!(!dir.join("labels").exists());
    assert!(!dir.join("depth/000001.png").exists());
    assert_eq!(
        fs::read_to_string(dir.join("notes.txt")).unwrap(),
        "keep me"
    );
    let ds = Dataset::open(&dir).unwrap();
    assert_eq!(ds.len(), 1);
    assert_eq!(ds.frame(0).unwrap().depth_mm, f.depth);
}

#[test]
fn writer_checks_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let frames = make_frames(3);
    let mut w = DatasetWriter::create(&dir, manifest(true, true)).unwrap();
    let enc = |f: &TestFrame| encode_frame(W, H, &f.depth, Some(&f.labels)).unwrap();

    // seq must start at 0.
    let err = w
        .write_frame(frames[1].record.clone(), &enc(&frames[1]))
        .unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::WriteSeq {
                expected: 0,
                found: 1,
                ..
            }
        ),
        "{err}"
    );

    // labels and truth presence must match the manifest.
    let no_labels = encode_frame(W, H, &frames[0].depth, None).unwrap();
    let err = w
        .write_frame(frames[0].record.clone(), &no_labels)
        .unwrap_err();
    assert!(
        matches!(err, DatasetError::InvalidFrame { seq: 0, .. }),
        "{err}"
    );
    let mut no_truth = frames[0].record.clone();
    no_truth.truth = None;
    let err = w.write_frame(no_truth, &enc(&frames[0])).unwrap_err();
    assert!(err.to_string().contains("has_truth"), "{err}");

    // image size must match the camera.
    let small = encode_frame(32, 24, &vec![0; 32 * 24], Some(&vec![0; 32 * 24])).unwrap();
    let err = w.write_frame(frames[0].record.clone(), &small).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::ImageSize {
                found_width: 32,
                found_height: 24,
                ..
            }
        ),
        "{err}"
    );

    // non-finite numbers are refused, naming the frame and joint.
    let mut nan = frames[0].record.clone();
    nan.encoders.insert("elbow".into(), f64::NAN);
    let err = w.write_frame(nan, &enc(&frames[0])).unwrap_err();
    assert!(
        matches!(err, DatasetError::NonFinite { seq: 0, .. }),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("frames.jsonl") && msg.contains("frame 0") && msg.contains("'elbow'"),
        "{msg}"
    );
    let mut inf = frames[0].record.clone();
    inf.truth
        .as_mut()
        .unwrap()
        .joint_positions
        .insert("wrist".into(), [0.0, f64::INFINITY, 1.0]);
    let err = w.write_frame(inf, &enc(&frames[0])).unwrap_err();
    assert!(err.to_string().contains("'wrist'"), "{err}");

    // After the refusals the writer still works.
    for f in &frames {
        w.write_frame(f.record.clone(), &enc(f)).unwrap();
    }
    assert_eq!(w.next_seq(), 3);
    // A repeated seq is refused.
    let err = w
        .write_frame(frames[2].record.clone(), &enc(&frames[2]))
        .unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::WriteSeq {
                expected: 3,
                found: 2,
                ..
            }
        ),
        "{err}"
    );
    w.finish().unwrap();
    assert_eq!(Dataset::open(&dir).unwrap().len(), 3);
}

#[test]
fn encode_frame_checks_lengths() {
    let err = encode_frame(W, H, &vec![0; N - 1], None).unwrap_err();
    assert!(
        matches!(err, DatasetError::PixelCount { what: "depth", got, .. } if got == N - 1),
        "{err}"
    );
    let err = encode_frame(W, H, &vec![0; N], Some(&vec![0; N + 1])).unwrap_err();
    assert!(
        matches!(err, DatasetError::PixelCount { what: "labels", .. }),
        "{err}"
    );
    assert!(matches!(
        encode_frame(0, 0, &[], None),
        Err(DatasetError::Encode { .. })
    ));
}

#[test]
fn file_names_grow_past_six_digits() {
    assert_eq!(armpose_dataset::depth_rel_path(0), "depth/000000.png");
    assert_eq!(
        armpose_dataset::labels_rel_path(999_999),
        "labels/999999.png"
    );
    assert_eq!(armpose_dataset::frame_file_stem(1_234_567), "1234567");
}
