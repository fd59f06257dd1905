//! Classification, voting and mean-shift on the shipped forest, on frames of the default robot in
//! the room with the structured-light model, and one kinematic correction. Run: cargo bench -p armpose-benches --bench classify
//! (`ARMPOSE_BENCH_FOREST=FILE` measures another forest of the default robot instead, e.g. for an
//! A/B against the shipped one in the same session without a rebuild).

use armpose_forest::SkeletonEstimator;
use armpose_forest::classify::Classifier;
use armpose_forest::vote::{VoteParams, cast_votes, estimate_joints};
use armpose_robot::{CorrectParams, Corrector, JointObservation};
use armpose_synth::{Generator, SynthConfig};
use criterion::{Criterion, criterion_group, criterion_main};

fn with_threads<R: Send>(n: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .expect("pool")
        .install(f)
}

fn bench_classify(c: &mut Criterion) {
    let robot = armpose_models::default_robot().expect("default robot");
    let other = std::env::var_os("ARMPOSE_BENCH_FOREST").map(std::path::PathBuf::from);
    let (forest, source) =
        armpose_models::forest_for(other.as_deref(), &robot).expect("the forest to measure");
    eprintln!("measuring {source}");
    let mut cfg = SynthConfig::defaults_for(&robot);
    cfg.seed = 99;
    cfg.fps = 1.0;
    let generator = Generator::new(&robot, cfg.clone()).expect("generator");
    let synth: Vec<_> = (0..8)
        .map(|i| generator.frame(i * 7).expect("frame"))
        .collect();
    let frames: Vec<Vec<u16>> = synth.iter().map(|f| f.image.depth_mm()).collect();
    let intr = cfg.intrinsics;
    let mut g = c.benchmark_group("classify");
    g.sample_size(20);
    for stride in [1u32, 2] {
        for threads in [1, 2] {
            let mut classifier = Classifier::new(forest.clone(), intr.width, intr.height, stride);
            let mut i = 0;
            g.bench_function(format!("full_frame_stride{stride}_{threads}t"), |b| {
                with_threads(threads, || {
                    b.iter(|| {
                        i = (i + 1) % frames.len();
                        classifier.classify(&frames[i]).expect("classify")
                    })
                })
            });
        }
    }
    // The clean-up by connected pieces alone (part of every classification above), and the
    // classification without it, side by side.
    let mut classifier = Classifier::new(forest.clone(), intr.width, intr.height, 1);
    let mut fixed: Vec<_> = frames
        .iter()
        .map(|f| classifier.classify(f).expect("classify"))
        .collect();
    let mut pieces =
        armpose_forest::pieces::Pieces::new(&forest.header.classes, Default::default());
    let mut i = 0;
    g.bench_function("piece_cleanup_stride1", |b| {
        b.iter(|| {
            i = (i + 1) % frames.len();
            pieces.apply(&mut fixed[i], &frames[i], intr.width)
        })
    });
    classifier.set_cleanup(None);
    g.bench_function("full_frame_stride1_2t_without_cleanup", |b| {
        with_threads(2, || {
            b.iter(|| {
                i = (i + 1) % frames.len();
                classifier.classify(&frames[i]).expect("classify")
            })
        })
    });
    // Votes and mean-shift for all joints on 2 threads.
    let params = VoteParams::default();
    let mut classifier = Classifier::new(forest.clone(), intr.width, intr.height, 1);
    let classified: Vec<_> = frames
        .iter()
        .map(|f| classifier.classify(f).expect("classify"))
        .collect();
    let mut i = 0;
    g.bench_function("votes_2t", |b| {
        with_threads(2, || {
            b.iter(|| {
                i = (i + 1) % frames.len();
                cast_votes(&forest, &classified[i], &frames[i], &intr, &params)
            })
        })
    });
    let votes: Vec<_> = frames
        .iter()
        .zip(&classified)
        .map(|(f, c)| cast_votes(&forest, c, f, &intr, &params))
        .collect();
    g.bench_function("meanshift_all_joints_2t", |b| {
        with_threads(2, || {
            b.iter(|| {
                i = (i + 1) % votes.len();
                estimate_joints(&votes[i], &params)
            })
        })
    });
    // What the vote stage runs: the strongest modes, chosen to fit the bones.
    let n_joints = forest.header.classes.n_joints();
    let mut skeleton = SkeletonEstimator::for_robot(&robot, true);
    let mut chosen = Vec::with_capacity(n_joints);
    g.bench_function("meanshift_skeleton_all_joints_2t", |b| {
        with_threads(2, || {
            b.iter(|| {
                i = (i + 1) % votes.len();
                skeleton.estimate_into(&votes[i], &params, &mut chosen);
                chosen.len()
            })
        })
    });
    // One kinematic correction of the encoder pose with the frame's joint estimates.
    let estimates: Vec<Vec<Option<JointObservation>>> = votes
        .iter()
        .map(|v| {
            estimate_joints(v, &params)
                .into_iter()
                .map(|e| {
                    e.map(|e| JointObservation {
                        position: e.position.map(f64::from),
                        confidence: e.confidence as f64,
                    })
                })
                .collect()
        })
        .collect();
    let mut corrector = Corrector::new(&robot, CorrectParams::default()).expect("corrector");
    g.bench_function("kinematic_correction", |b| {
        b.iter(|| {
            i = (i + 1) % estimates.len();
            corrector
                .correct(&robot, &synth[i].encoders, &estimates[i], None)
                .expect("correction")
        })
    });
    g.finish();
}

criterion_group!(benches, bench_classify);
criterion_main!(benches);
