//! `armpose train`: train a forest on synthetic datasets.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use armpose_dataset::Dataset;
use armpose_forest::training_set::Sampling;
use armpose_forest::{FeatureParams, TrainParams, TrainingSet, model_file, train_forest};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

/// Arguments of `armpose train`.
#[derive(Args)]
pub struct TrainArgs {
    /// Training dataset directories (from `armpose synth`), one or more.
    #[arg(long = "data", required = true)]
    data: Vec<PathBuf>,
    /// Use only the first this many frames of each dataset (default: all), e.g. to measure
    /// accuracy against the training set's size.
    #[arg(long)]
    frames: Option<usize>,
    /// Where to write the forest.
    #[arg(long)]
    out: PathBuf,
    /// Replace existing files (the forest, the exported samples).
    #[arg(long)]
    overwrite: bool,
    /// The robot (default: the one the datasets show).
    #[arg(long)]
    robot: Option<PathBuf>,
    #[arg(long, default_value_t = 5)]
    trees: u32,
    #[arg(long, default_value_t = 20)]
    max_depth: u32,
    #[arg(long, default_value_t = 15)]
    min_samples_leaf: u32,
    /// Candidate features per split node.
    #[arg(long, default_value_t = 100)]
    candidates: u32,
    /// Candidate thresholds per feature.
    #[arg(long, default_value_t = 10)]
    thresholds: u32,
    /// Foreground (robot part) pixels sampled per image.
    #[arg(long, default_value_t = 2000)]
    fg_pixels: u32,
    /// Background pixels sampled per image.
    #[arg(long, default_value_t = 1000)]
    bg_pixels: u32,
    /// Share the foreground pixels of an image equally among its parts in view instead of
    /// drawing them uniformly (where the large near parts take most of them).
    #[arg(long)]
    balanced_parts: bool,
    /// Fraction of the images each tree sees.
    #[arg(long, default_value_t = 0.5)]
    image_fraction: f64,
    /// Split candidates are scored on at most this many samples of a node.
    #[arg(long, default_value_t = 20_000)]
    max_split_samples: u32,
    /// Largest probe offset, pixels.
    #[arg(long, default_value_t = 60)]
    window: i16,
    /// Scale probe offsets by 1 m / depth (Shotton et al.); the paper does not.
    #[arg(long)]
    normalize: bool,
    /// Depth that invalid pixels read, millimetres (not nearer than the sensor's far range).
    #[arg(long, default_value_t = 3000)]
    d_max_mm: u16,
    /// Weight classes by inverse frequency.
    #[arg(long)]
    class_weighting: bool,
    /// Train on pre-segmented data: robot pixels only, no background class.
    #[arg(long)]
    no_background: bool,
    /// Leaf votes longer than this are dropped (metres): far pixels vote unreliably.
    #[arg(long, default_value_t = 0.3)]
    max_vote_offset: f32,
    /// Weigh each leaf vote by its mode's count alone (the paper) instead of count x agreement.
    #[arg(long)]
    count_weights: bool,
    /// Stop at nodes that hold one part (the paper's pure-Gini trees) instead of splitting them further
    /// by the spread of their joint offsets.
    #[arg(long)]
    gini_only: bool,
    /// Share of a node's weight its main part must hold for the node to be split by joint offsets.
    #[arg(long, default_value_t = 0.95)]
    offset_split_purity: f64,
    /// Leaf-vote mean-shift bandwidth b*, metres.
    #[arg(long, default_value_t = 0.05)]
    vote_bandwidth: f32,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also write the sampled training pixels as CSV (image, x, y, class), for comparisons
    /// with other learners on exactly the same data (benches/forest_vs_sklearn.py).
    #[arg(long)]
    export_samples: Option<PathBuf>,
}

/// Runs `armpose train`.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    crate::output::refuse_existing(&args.out, args.overwrite)?;
    if let Some(samples) = &args.export_samples {
        crate::output::refuse_existing(samples, args.overwrite)?;
    }
    if args.frames == Some(0) {
        anyhow::bail!("--frames must be at least 1 (leave it out to use every frame)");
    }
    let first = Dataset::open(&args.data[0])
        .with_context(|| format!("opening {}", args.data[0].display()))?;
    let robot =
        crate::robot_arg::for_dataset(args.robot.as_ref(), first.manifest(), &args.data[0])?;
    if let Some(far) = first
        .manifest()
        .generator
        .get("sensor")
        .and_then(|s| s.get("range_m"))
        .and_then(|r| r.get(1))
        .and_then(|v| v.as_f64())
        && (args.d_max_mm as f64) < far * 1000.0 - 0.5
    {
        bail!(
            "--d-max-mm {} is nearer than the sensor's far range {far} m: invalid pixels would read as real depth",
            args.d_max_mm
        );
    }
    drop(first);
    let params = TrainParams {
        trees: args.trees,
        max_depth: args.max_depth,
        min_samples_leaf: args.min_samples_leaf,
        candidates: args.candidates,
        thresholds: args.thresholds,
        image_fraction: args.image_fraction,
        max_split_samples: args.max_split_samples,
        class_weighting: args.class_weighting,
        seed: args.seed,
        max_vote_offset_m: args.max_vote_offset,
        split_pure_by_offsets: !args.gini_only,
        offset_split_purity: args.offset_split_purity,
        vote_bandwidth: args.vote_bandwidth,
        vote_weighting: if args.count_weights {
            armpose_forest::train::VoteWeighting::Count
        } else {
            armpose_forest::train::VoteWeighting::Agreement
        },
        ..TrainParams::default()
    };
    let features = FeatureParams {
        window_px: args.window,
        normalize: args.normalize,
        d_max_mm: args.d_max_mm,
    };
    // Refused before minutes of reading, not after.
    params.validate()?;
    let classes = crate::robot_arg::class_table(&robot);
    let hash = robot.table_hash();
    let start = Instant::now();
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg} [{bar:40}] {pos}/{len}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_message("reading frames");
    let sampling = Sampling {
        foreground: args.fg_pixels,
        background: if args.no_background {
            0
        } else {
            args.bg_pixels
        },
        seed: args.seed,
        frames_per_dataset: args.frames,
        presegment: args.no_background,
        balanced_parts: args.balanced_parts,
    };
    let set = TrainingSet::load(
        &args.data,
        classes,
        (&robot.name, &hash),
        sampling,
        &|n, total| {
            bar.set_length(total as u64);
            bar.set_position(n as u64);
        },
    )?;
    bar.finish_and_clear();
    let load_s = start.elapsed().as_secs_f64();
    eprintln!(
        "{} images ({} skipped), {} sampled pixels, {} classes, {} joints; read in {:.1} s",
        set.images.len(),
        set.skipped.len(),
        set.n_samples(),
        set.classes.n_classes(),
        set.classes.n_joints(),
        load_s
    );
    for s in &set.skipped {
        eprintln!("  skipped: {s}");
    }
    if let Some(path) = &args.export_samples {
        write_samples(path, &set).with_context(|| format!("writing {}", path.display()))?;
    }
    let spinner = ProgressBar::new_spinner();
    let t0 = Instant::now();
    let forest = train_forest(
        &set,
        &params,
        &features,
        !args.no_background,
        (&robot.name, &hash),
        &|t, level, nodes| {
            spinner.set_message(format!(
                "training tree {}/{}: level {level}, {nodes} nodes",
                t + 1,
                params.trees
            ));
            spinner.tick();
        },
    )?;
    spinner.finish_and_clear();
    let train_s = t0.elapsed().as_secs_f64();
    let bytes = model_file::save(&forest, &args.out)?;
    let leaves: usize = forest.trees.iter().map(|t| t.n_leaves()).sum();
    let depth = forest.trees.iter().map(|t| t.depth()).max().unwrap_or(0);
    let votes: usize = forest.trees.iter().map(|t| t.votes.len()).sum();
    println!(
        "trained {} trees ({} nodes, {leaves} leaves, depth up to {depth}, {votes} votes) in {:.1} s (+{:.1} s reading); wrote {} ({:.1} MB)",
        forest.trees.len(),
        forest.n_nodes(),
        train_s,
        load_s,
        args.out.display(),
        bytes as f64 / 1e6
    );
    Ok(())
}

/// Writes every sampled pixel as `image,x,y,class` (image: index over all datasets' readable frames).
fn write_samples(path: &std::path::Path, set: &TrainingSet) -> std::io::Result<()> {
    use std::io::Write;
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(w, "image,x,y,class")?;
    for (i, img) in set.images.iter().enumerate() {
        for s in &img.samples {
            writeln!(w, "{i},{},{},{}", s.x, s.y, s.class)?;
        }
    }
    w.flush()
}
