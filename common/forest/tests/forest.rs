//! Hand-made cases with known answers: Gini, the split search, mean-shift, the model file.

use armpose_dataset::Intrinsics;
use armpose_forest::meanshift::{MeanShiftParams, mean_shift};
use armpose_forest::model_file;
use armpose_forest::train::gini;
use armpose_forest::training_set::PixelSample;
use armpose_forest::{
    ClassTable, FeatureParams, Forest, ForestError, TrainParams, TrainingImage, TrainingSet,
    train_forest,
};

#[test]
fn gini_of_hand_made_histograms() {
    // Pure: 1 - 1 = 0. Two equal classes: 1 - (1/4 + 1/4) = 0.5. (3, 1): 1 - (9/16 + 1/16) = 0.375.
    assert_eq!(gini(&[4.0, 0.0]).0, 0.0);
    assert!((gini(&[2.0, 2.0]).0 - 0.5).abs() < 1e-12);
    assert!((gini(&[3.0, 1.0]).0 - 0.375).abs() < 1e-12);
    assert_eq!(gini(&[3.0, 1.0]).1, 4.0);
    assert_eq!(gini(&[0.0, 0.0]), (0.0, 0.0));
}

#[test]
fn mean_shift_finds_the_clusters_and_their_cardinality() {
    let mut pts = Vec::new();
    for i in 0..10 {
        pts.push([0.001 * i as f32, 0.0, 0.0]); // 10 points within 1 cm of the origin
    }
    for i in 0..5 {
        pts.push([1.0, 0.002 * i as f32, 0.0]); // 5 points near (1, 0, 0)
    }
    let p = MeanShiftParams::with_bandwidth(0.05);
    let modes = mean_shift(&pts, None, &p);
    assert_eq!(modes.len(), 2);
    assert_eq!(modes[0].count, 10);
    assert!(
        (modes[0].position[0] - 0.0045).abs() < 1e-3,
        "{:?}",
        modes[0]
    );
    assert_eq!(modes[1].count, 5);
    assert!((modes[1].position[0] - 1.0).abs() < 1e-3);
    // Heavier weights make the small cluster the strongest.
    let w: Vec<f32> = (0..15).map(|i| if i < 10 { 1.0 } else { 10.0 }).collect();
    let weighted = mean_shift(&pts, Some(&w), &p);
    assert!((weighted[0].position[0] - 1.0).abs() < 1e-3 && weighted[0].weight == 50.0);
    // Points spread over 4 cm with b = 5 cm: one mode, not several.
    let spread: Vec<[f32; 3]> = (0..40).map(|i| [0.001 * i as f32, 0.0, 0.0]).collect();
    assert_eq!(mean_shift(&spread, None, &p).len(), 1);
    // NaN points are ignored, nothing at all gives nothing.
    assert_eq!(mean_shift(&[[f32::NAN, 0.0, 0.0]], None, &p).len(), 0);
}

/// A 64 x 48 image: a "part" rectangle at 1 m in front of background at 2 m.
fn toy_set() -> TrainingSet {
    let (w, h) = (64u32, 48u32);
    let mut images = Vec::new();
    for k in 0..6 {
        let x0 = 10 + 4 * k; // the part moves between images
        let mut depth = vec![2000u16; (w * h) as usize];
        let mut samples = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let part = x >= x0 && x < x0 + 16 && (12..36).contains(&y);
                if part {
                    depth[(y * w + x) as usize] = 1000;
                }
                samples.push(PixelSample {
                    x: x as u16,
                    y: y as u16,
                    class: part as u8,
                });
            }
        }
        // The joint sits 10 cm behind the part's centre, in the camera frame.
        let cx = (x0 + 8) as f64;
        let joint = [((cx - 32.0) / 50.0 * 1.1) as f32, 0.0, 1.1];
        images.push(TrainingImage {
            depth_mm: depth,
            samples,
            joints: vec![Some(joint)],
        });
    }
    TrainingSet {
        camera: Intrinsics {
            width: w,
            height: h,
            fx: 50.0,
            fy: 50.0,
            cx: 32.0,
            cy: 24.0,
        },
        classes: ClassTable {
            class_names: vec!["background".into(), "part".into()],
            joint_names: vec!["j".into()],
            votes_for: vec![vec![], vec![0]],
        },
        images,
        skipped: vec![],
    }
}

/// A forest of `trees` trees at most `depth` deep trained on the toy set with probes up to
/// `window` pixels, for robot hash `hash`; and its feature parameters.
fn toy_forest(window: i16, trees: u32, depth: u32, hash: &str) -> (Forest, FeatureParams) {
    toy_forest_normalized(window, trees, depth, hash, false)
}

/// [`toy_forest`], with depth-normalised probes or not.
fn toy_forest_normalized(
    window: i16,
    trees: u32,
    depth: u32,
    hash: &str,
    normalize: bool,
) -> (Forest, FeatureParams) {
    let f = FeatureParams {
        window_px: window,
        normalize,
        d_max_mm: 3000,
    };
    let forest = train_forest(
        &toy_set(),
        &toy_params(trees, depth),
        &f,
        true,
        ("toy", hash),
        &|_, _, _| {},
    )
    .unwrap();
    (forest, f)
}

fn toy_params(trees: u32, depth: u32) -> TrainParams {
    TrainParams {
        trees,
        max_depth: depth,
        min_samples_leaf: 5,
        candidates: 50,
        image_fraction: 1.0,
        max_vote_offset_m: 1.0,
        ..TrainParams::default()
    }
}

/// A 64 x 48 image split in two: a "part" at 1 m left of x = 32, background at 2 m right of it.
fn step_set() -> TrainingSet {
    let (w, h) = (64u32, 48u32);
    let mut depth = vec![2000u16; (w * h) as usize];
    let mut samples = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let part = x < 32;
            if part {
                depth[(y * w + x) as usize] = 1000;
            }
            samples.push(PixelSample {
                x: x as u16,
                y: y as u16,
                class: part as u8,
            });
        }
    }
    let mut set = toy_set();
    set.images = vec![TrainingImage {
        depth_mm: depth,
        samples,
        joints: vec![Some([0.0, 0.0, 1.1])],
    }];
    set
}

#[test]
fn the_split_search_separates_a_depth_step_at_the_root() {
    // Differences of depth alone cannot tell the part from the background inside either half; but a
    // probe 32 or more pixels to the left of the pixel itself (dv = 0) reads d_max = 3000 outside the
    // image for every part pixel (phi = 3000 - 1000 = 2000) and the part or d_max for every
    // background pixel (phi = 1000 - 2000 = -1000 or 3000 - 2000 = 1000): a threshold of 2000
    // separates them exactly. The search must find such a feature among its 100 candidates.
    let set = step_set();
    let f = FeatureParams {
        window_px: 40,
        normalize: false,
        d_max_mm: 3000,
    };
    let params = TrainParams {
        candidates: 100,
        ..toy_params(1, 1)
    };
    let forest = train_forest(&set, &params, &f, true, ("toy", "00"), &|_, _, _| {}).unwrap();
    let t = &forest.trees[0];
    assert_eq!(t.nodes.len(), 3, "a root split and two leaves");
    let root = t.nodes[0];
    assert!(root.leaf_index().is_none());
    for l in 0..2 {
        let h = &t.leaf_hist[l * 2..l * 2 + 2];
        assert_eq!(h[0].max(h[1]), 255, "leaf {l} is pure, histogram {h:?}");
    }
    assert!(
        root.threshold > 1000 && root.threshold <= 2000,
        "threshold {}",
        root.threshold
    );
    // The part leaf votes for the joint: the mode of the offsets to (0, 0, 1.1) from the part's
    // points at z = 1.0; the background leaf never votes.
    let part_leaf = (0..2u32)
        .find(|&l| t.leaf_hist[l as usize * 2 + 1] == 255)
        .unwrap();
    let votes = t.leaf_votes(part_leaf);
    assert_eq!(votes.len(), 1);
    assert!((votes[0].offset_mm[2] - 100).abs() <= 2, "{:?}", votes[0]);
    assert!(t.leaf_votes(1 - part_leaf).is_empty());
}

#[test]
fn training_is_deterministic_for_a_seed() {
    let set = toy_set();
    let f = FeatureParams {
        window_px: 8,
        normalize: false,
        d_max_mm: 3000,
    };
    let a = train_forest(
        &set,
        &toy_params(2, 6),
        &f,
        true,
        ("toy", "00"),
        &|_, _, _| {},
    )
    .unwrap();
    let b = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| {
            train_forest(
                &set,
                &toy_params(2, 6),
                &f,
                true,
                ("toy", "00"),
                &|_, _, _| {},
            )
            .unwrap()
        });
    assert_eq!(a, b);
}

#[test]
fn model_file_round_trip_and_every_bad_file() {
    let (forest, _) = toy_forest(8, 2, 4, "abcd");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("toy.forest");
    model_file::save(&forest, &path).unwrap();
    assert_eq!(model_file::load(&path).unwrap(), forest);
    assert_eq!(model_file::read_header(&path).unwrap(), forest.header);
    model_file::load_for_robot(&path, "toy", "ABCD").expect("hash compare ignores case");
    let bytes = std::fs::read(&path).unwrap();
    let write = |name: &str, b: &[u8]| {
        let p = dir.path().join(name);
        std::fs::write(&p, b).unwrap();
        p
    };
    let named = |e: &ForestError, p: &std::path::Path| {
        assert!(e.to_string().contains(&p.display().to_string()), "{e}")
    };

    // Files of versions 1 (their header ends before the vote lengths), 2 (before the position
    // scale), 3 (before the vote sources) and 4 (before the camera) still load, without what they
    // lack but the camera, which every trained forest's notes hold. Written without a camera, the
    // header's last four bytes are the empty vote lengths' length, the absent scale's tag, the
    // empty vote sources' length and the absent camera's tag.
    assert!(
        forest.header.camera.is_some(),
        "training records the camera"
    );
    let mut no_camera = forest.clone();
    no_camera.header.camera = None;
    let no_camera_path = dir.path().join("no-camera.forest");
    model_file::save(&no_camera, &no_camera_path).unwrap();
    assert_eq!(model_file::load(&no_camera_path).unwrap(), no_camera);
    let plain = std::fs::read(&no_camera_path).unwrap();
    let hlen = u32::from_le_bytes(plain[12..16].try_into().unwrap()) as usize;
    assert_eq!(&plain[16 + hlen - 4..16 + hlen], &[0, 0, 0, 0]);
    for (version, cut) in [(1u32, 4usize), (2, 3), (3, 2), (4, 1)] {
        let mut old = plain[..8].to_vec();
        old.extend_from_slice(&version.to_le_bytes());
        old.extend_from_slice(&((hlen - cut) as u32).to_le_bytes());
        old.extend_from_slice(&plain[16..16 + hlen - cut]);
        old.extend_from_slice(&plain[16 + hlen..]);
        let name = format!("v{version}.forest");
        assert_eq!(model_file::load(&write(&name, &old)).unwrap(), forest);
    }
    // The position scale round-trips, and one that is not a positive length is refused.
    let mut scaled = forest.clone();
    scaled.header.position_sigma_m = Some(0.02);
    model_file::save(&scaled, &dir.path().join("scaled.forest")).unwrap();
    assert_eq!(
        model_file::read_header(&dir.path().join("scaled.forest")).unwrap(),
        scaled.header
    );
    scaled.header.position_sigma_m = Some(f64::NAN);
    model_file::save(&scaled, &dir.path().join("nan.forest")).unwrap();
    let e = model_file::load(&dir.path().join("nan.forest")).unwrap_err();
    assert!(e.to_string().contains("position scale"), "{e}");
    // Vote lengths round-trip, and a wrong number of them is refused.
    let mut tuned = forest.clone();
    tuned.header.vote_lengths_m = vec![0.1; forest.header.classes.n_joints()];
    model_file::save(&tuned, &dir.path().join("tuned.forest")).unwrap();
    assert_eq!(
        model_file::load(&dir.path().join("tuned.forest")).unwrap(),
        tuned
    );
    tuned.header.vote_lengths_m.push(0.1);
    assert!(model_file::save(&tuned, &dir.path().join("bad.forest")).is_ok());
    assert!(matches!(
        model_file::load(&dir.path().join("bad.forest")).unwrap_err(),
        ForestError::Corrupt { .. }
    ));

    // Vote sources round-trip; a wrong number of them, or a source that may not vote for its
    // joint, is refused.
    let nj = forest.header.classes.n_joints();
    let voter = (0..forest.header.classes.n_classes() as u16)
        .find(|&c| forest.header.classes.votes_for[c as usize].contains(&0))
        .expect("a class that votes for joint 0");
    let non_voter = (0..forest.header.classes.n_classes() as u16)
        .find(|&c| !forest.header.classes.votes_for[c as usize].contains(&0))
        .expect("a class that does not vote for joint 0 (background)");
    let mut sourced = forest.clone();
    sourced.header.vote_sources = vec![Vec::new(); nj];
    sourced.header.vote_sources[0] = vec![voter];
    model_file::save(&sourced, &dir.path().join("sourced.forest")).unwrap();
    assert_eq!(
        model_file::load(&dir.path().join("sourced.forest")).unwrap(),
        sourced
    );
    for (name, sources) in [
        ("few-sources.forest", vec![vec![voter]; nj + 1]),
        ("bad-source.forest", {
            let mut v = vec![Vec::new(); nj];
            v[0] = vec![non_voter];
            v
        }),
    ] {
        let mut bad = forest.clone();
        bad.header.vote_sources = sources;
        model_file::save(&bad, &dir.path().join(name)).unwrap();
        let e = model_file::load(&dir.path().join(name)).unwrap_err();
        assert!(
            matches!(e, ForestError::Corrupt { .. }) && e.to_string().contains("vote source"),
            "{name}: {e}"
        );
    }

    let p = write("cut.forest", &bytes[..bytes.len() - 10]);
    let e = model_file::load(&p).unwrap_err();
    assert!(matches!(e, ForestError::Truncated { .. }), "{e}");
    named(&e, &p);

    let p = write("head.forest", &bytes[..20]);
    assert!(matches!(
        model_file::load(&p).unwrap_err(),
        ForestError::Truncated { .. } | ForestError::Corrupt { .. }
    ));

    let mut flipped = bytes.clone();
    let last = flipped.len() - 3;
    flipped[last] ^= 0x40;
    let p = write("flip.forest", &flipped);
    let e = model_file::load(&p).unwrap_err();
    assert!(
        matches!(e, ForestError::Corrupt { .. }) && e.to_string().contains("checksum"),
        "{e}"
    );

    // Decoding compiled-in bytes skips only the checksum: the same forest from good bytes, and
    // the other checks still refuse a cut or grown body.
    assert_eq!(model_file::decode_embedded(&bytes, &path).unwrap(), forest);
    let e = model_file::decode_embedded(&bytes[..bytes.len() - 10], &path).unwrap_err();
    assert!(matches!(e, ForestError::Truncated { .. }), "{e}");
    let mut grown = bytes.clone();
    grown.push(0);
    assert!(matches!(
        model_file::decode_embedded(&grown, &path).unwrap_err(),
        ForestError::Corrupt { .. }
    ));

    let p = write("png.forest", b"\x89PNG\r\n\x1a\n....");
    assert!(matches!(
        model_file::load(&p).unwrap_err(),
        ForestError::NotAForest { .. }
    ));

    let mut v6 = bytes.clone();
    v6[8..12].copy_from_slice(&6u32.to_le_bytes());
    let p = write("v6.forest", &v6);
    let e = model_file::load(&p).unwrap_err();
    assert!(
        matches!(
            e,
            ForestError::Version {
                found: 6,
                expected: 5,
                ..
            }
        ),
        "{e}"
    );

    let mut extra = bytes.clone();
    extra.push(0);
    assert!(matches!(
        model_file::load(&write("extra.forest", &extra)).unwrap_err(),
        ForestError::Corrupt { .. }
    ));

    let e = model_file::load_for_robot(&path, "panda", "ffff").unwrap_err();
    assert!(
        matches!(e, ForestError::WrongRobot { .. })
            && e.to_string().contains("'toy'")
            && e.to_string().contains("'panda'"),
        "{e}"
    );

    assert!(matches!(
        model_file::load(&dir.path().join("missing.forest")).unwrap_err(),
        ForestError::Io { .. }
    ));
}

#[test]
fn the_classifier_labels_the_toy_part_and_its_votes_find_the_joint() {
    use armpose_forest::classify::Classifier;
    use armpose_forest::vote::{VoteParams, cast_votes, estimate_joints};
    let set = toy_set();
    // Probes must reach beyond the part (16 x 24 px) to tell its inside from the background's.
    let (forest, _) = toy_forest(30, 3, 8, "00");
    let img = &set.images[2];
    let mut c = Classifier::new(forest, 64, 48, 1);
    let out = c.classify(&img.depth_mm).unwrap();
    let mut wrong = 0;
    for (i, &l) in out.labels.iter().enumerate() {
        let truth = if img.depth_mm[i] == 1000 { 3 } else { 1 };
        wrong += (l != truth) as usize;
    }
    assert!(
        wrong * 50 < out.labels.len(),
        "{wrong} of {} pixels wrong",
        out.labels.len()
    );
    let params = VoteParams::default();
    let votes = cast_votes(&c.forest, &out, &img.depth_mm, &set.camera, &params);
    let est = estimate_joints(&votes, &params)[0].expect("an estimate");
    let t = img.joints[0].unwrap();
    let err = ((est.position[0] - t[0]).powi(2)
        + (est.position[1] - t[1]).powi(2)
        + (est.position[2] - t[2]).powi(2))
    .sqrt();
    assert!(
        err < 0.03,
        "joint error {err} m, estimate {est:?}, truth {t:?}"
    );
    assert!(
        c.classify(&[0u16; 10]).is_err(),
        "a frame of the wrong size is an error"
    );
}

#[test]
fn bad_training_parameters_are_refused_with_their_name() {
    let set = toy_set();
    let f = FeatureParams {
        window_px: 8,
        normalize: false,
        d_max_mm: 3000,
    };
    let train = |p: TrainParams, f: &FeatureParams| {
        train_forest(&set, &p, f, true, ("toy", "00"), &|_, _, _| {})
    };
    for (p, word) in [
        (
            TrainParams {
                trees: 0,
                ..toy_params(1, 4)
            },
            "trees",
        ),
        (
            TrainParams {
                image_fraction: 1.5,
                ..toy_params(1, 4)
            },
            "image_fraction",
        ),
        (
            TrainParams {
                offset_split_purity: 0.0,
                ..toy_params(1, 4)
            },
            "offset_split_purity",
        ),
        (
            TrainParams {
                max_depth: armpose_forest::train::MAX_DEPTH + 1,
                ..toy_params(1, 4)
            },
            "max_depth",
        ),
    ] {
        let e = train(p, &f).unwrap_err();
        assert!(
            matches!(e, ForestError::Params(_)) && e.to_string().contains(word),
            "{e}"
        );
    }
    let no_window = FeatureParams {
        window_px: 0,
        ..f.clone()
    };
    assert!(matches!(
        train(toy_params(1, 4), &no_window).unwrap_err(),
        ForestError::Params(_)
    ));
}

#[test]
fn a_stride_set_on_the_fly_classifies_as_a_classifier_made_for_it() {
    use armpose_forest::classify::Classifier;
    let set = toy_set();
    let (forest, _) = toy_forest(30, 3, 8, "00");
    let img = &set.images[2];
    let mut adaptive = Classifier::new(forest.clone(), 64, 48, 1);
    let full = adaptive.classify(&img.depth_mm).unwrap();
    for stride in [3, 2, 1] {
        adaptive.set_stride(stride);
        assert_eq!(adaptive.stride(), stride);
        let got = adaptive.classify(&img.depth_mm).unwrap();
        let want = Classifier::new(forest.clone(), 64, 48, stride)
            .classify(&img.depth_mm)
            .unwrap();
        assert_eq!(
            (got.width, got.height, got.stride),
            (want.width, want.height, stride)
        );
        assert_eq!(got.labels, want.labels, "stride {stride}");
        assert_eq!(got.leaves, want.leaves, "stride {stride}");
    }
    // Back at stride 1 after the coarser grids: the first frame's labels again.
    assert_eq!(
        adaptive.classify(&img.depth_mm).unwrap().labels,
        full.labels
    );
    adaptive.set_stride(0);
    assert_eq!(adaptive.stride(), 1, "stride 0 counts as 1");
}

#[test]
fn the_fast_classifier_gives_the_labels_of_a_plain_walk_through_every_tree() {
    use armpose_forest::classify::Classifier;
    use armpose_forest::depth::DepthView;
    use armpose_forest::{Probe, label_of_class};
    let set = toy_set();
    // Fixed probes, and probes scaled by the pixel's depth (Shotton's), read alike in training.
    for normalize in [false, true] {
        let (forest, f) = toy_forest_normalized(30, 5, 8, "00", normalize);
        let nc = forest.header.classes.n_classes();
        let mut c = Classifier::new(forest.clone(), 64, 48, 1);
        // The forest's own labels, without the clean-up by pieces.
        c.set_cleanup(None);
        for img in &set.images {
            // Holes of no return, which the classifier skips.
            let mut depth = img.depth_mm.clone();
            // Nearer than in training (0.6 m and 1.2 m), so that normalised probes reach farther.
            for d in depth.iter_mut() {
                *d = *d * 3 / 5;
            }
            for i in (0..depth.len()).step_by(7) {
                depth[i] = 0;
            }
            let out = c.classify(&depth).unwrap();
            let view = DepthView {
                width: 64,
                height: 48,
                depth_mm: &depth,
            };
            let mut early = 0;
            for (i, &label) in out.labels.iter().enumerate() {
                let (x, y) = ((i % 64) as i32, (i / 64) as i32);
                if depth[i] == 0 {
                    assert_eq!(label, 0, "pixel {i} has no depth");
                    continue;
                }
                let mut sum = vec![0u32; nc];
                for (t, tree) in forest.trees.iter().enumerate() {
                    let mut n = 0usize;
                    let leaf = loop {
                        let node = tree.nodes[n];
                        if let Some(l) = node.leaf_index() {
                            break l as usize;
                        }
                        let p = Probe {
                            du: node.du,
                            dv: node.dv,
                        };
                        let go_right = p.eval(&view, x, y, &f) >= node.threshold as i32;
                        n = node.child as usize + go_right as usize;
                    };
                    // The same leaf, unless the pixel left the forest as background before tree t.
                    let fast = out.leaves[i * 5 + t];
                    assert!(
                        fast == u32::MAX || fast as usize == leaf,
                        "pixel {i}, tree {t} (normalised probes: {normalize}): leaf {fast}, plain walk {leaf}"
                    );
                    for (s, &h) in sum
                        .iter_mut()
                        .zip(&tree.leaf_hist[leaf * nc..(leaf + 1) * nc])
                    {
                        *s += h as u32;
                    }
                }
                let best = (0..nc).fold(0, |b, k| if sum[k] > sum[b] { k } else { b });
                assert_eq!(
                    label,
                    label_of_class(best),
                    "pixel {i} (normalised probes: {normalize}): sums {sum:?}"
                );
                early +=
                    (out.leaves[i * 5 + 4] == u32::MAX && out.leaves[i * 5] != u32::MAX) as usize;
            }
            // Background this clear-cut leaves before the last tree.
            assert!(early > 0, "no pixel left the forest early");
        }
    }
}

#[test]
fn the_estimator_for_a_robot_weighs_its_bones_unless_told_not_to() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/dual_wam");
    let robot = armpose_robot::Robot::load(&dir).unwrap();
    let with = armpose_forest::SkeletonEstimator::for_robot(&robot, true);
    assert_eq!(with.n_bones(), robot.estimated_bones().len());
    assert_eq!(with.n_bones(), 28, "the default robot's bones");
    let without = armpose_forest::SkeletonEstimator::for_robot(&robot, false);
    assert_eq!(without.n_bones(), 0);
}
