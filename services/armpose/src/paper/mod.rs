//! `armpose paper`: the paper's experiments (Bohg et al., ICRA 2014, Figs. 6-9 and 11) in one
//! command, with what lies beyond them (the pose correction, the speed), written as one page.
//!
//! - [`plan`]: the sizes of the quick and the full run, and the forests' names.
//! - [`runner`]: each dataset, forest and evaluation as a step in a child process, reused on a
//!   re-run.
//! - [`page`]: the figures and `index.md`, each figure beside what the paper found.

mod page;
mod plan;
mod runner;

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;

use plan::{ForestSpec, Plan};
use runner::Runner;

/// Arguments of `armpose paper`.
#[derive(Args)]
pub struct PaperArgs {
    /// Small sets and forests: a first look in minutes (the full run takes about 40 minutes on
    /// two cores).
    #[arg(long)]
    quick: bool,
    /// The run's folder: datasets, forests, evaluations, step logs and the page (index.md).
    #[arg(long, default_value = "out/paper")]
    out: PathBuf,
    /// Make every dataset, forest and evaluation again, also those a previous run finished.
    #[arg(long)]
    fresh: bool,
    /// Write into an --out folder that holds files but no earlier run of this command.
    #[arg(long)]
    overwrite: bool,
    /// Seed of the run: the same seed makes the same datasets and forests.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Frames of the training dataset (default: the mode's).
    #[arg(long)]
    train_frames: Option<usize>,
    /// Frames of the validation dataset of the grid search (default: the mode's).
    #[arg(long)]
    val_frames: Option<usize>,
    /// Frames of the test dataset (default: the mode's).
    #[arg(long)]
    test_frames: Option<usize>,
    /// Training frames of the forests of Figs. 6, 7, 9 and 11 (default: the mode's).
    #[arg(long)]
    study_frames: Option<usize>,
    /// Fig. 8's training-set sizes, comma-separated (default: the mode's).
    #[arg(long, value_delimiter = ',')]
    sizes: Option<Vec<usize>>,
    /// Fig. 6's minimum samples per leaf, comma-separated (default: 5,10,15,25,50,100).
    #[arg(long, value_delimiter = ',')]
    leaf_sizes: Option<Vec<u32>>,
    /// Trees per forest (default: 5, the paper's).
    #[arg(long)]
    trees: Option<u32>,
    /// Depth of the trees at most (default: 20).
    #[arg(long)]
    max_depth: Option<u32>,
    /// Held-out 30 Hz sequences for the pose correction's errors (default: the mode's).
    #[arg(long)]
    sequences: Option<usize>,
    /// Frames per sequence (default: the mode's).
    #[arg(long)]
    sequence_frames: Option<usize>,
    /// Seconds of the live service set for the pipeline's speed; 0 leaves it out (default: the
    /// mode's).
    #[arg(long)]
    demo_seconds: Option<f64>,
}

impl PaperArgs {
    /// The mode's plan with the options given on top.
    fn plan(&self) -> anyhow::Result<Plan> {
        let mut p = if self.quick {
            Plan::quick(self.seed)
        } else {
            Plan::full(self.seed)
        };
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = &self.$f { p.$f = v.clone(); } )* };
        }
        set!(
            train_frames,
            val_frames,
            test_frames,
            study_frames,
            sizes,
            leaf_sizes,
            trees,
            max_depth,
            sequences,
            sequence_frames,
            demo_seconds
        );
        p.sizes.sort_unstable();
        p.sizes.dedup();
        p.leaf_sizes.sort_unstable();
        p.leaf_sizes.dedup();
        p.check()?;
        Ok(p)
    }
}

/// `--no-cleanup --all-leaf-votes --max-vote-offset 0.3 --no-skeleton`: the paper's inference,
/// with which the paper's figures are reproduced.
const PAPER_INFERENCE: [&str; 5] = [
    "--no-cleanup",
    "--all-leaf-votes",
    "--max-vote-offset",
    "0.3",
    "--no-skeleton",
];

/// The evaluations a page is made from, by what they are.
pub struct Evaluations {
    /// Fig. 6: per minimum samples per leaf, the validation report.
    pub grid: Vec<(u32, PathBuf)>,
    /// The minimum samples per leaf the grid chose.
    pub chosen_leaf: u32,
    /// Fig. 7: the study forest without class weighting, on the test set.
    pub unweighted: PathBuf,
    /// Figs. 7, 9, 11: the study forest (weighted, with background), on the test set.
    pub study: PathBuf,
    /// Figs. 9, 11: the study forest trained on pre-segmented depth, on the test set.
    pub presegmented: PathBuf,
    /// Fig. 8: per training-set size, the test report.
    pub sizes: Vec<(usize, PathBuf)>,
    /// The study forest with this project's inference (clean-up, skeleton, own-joint votes).
    pub study_ours: PathBuf,
    /// The shipped forest with this project's inference, on the test set.
    pub shipped: PathBuf,
    /// The shipped forest's `eval --sequence` reports of the 30 Hz sequences.
    pub sequences: Vec<PathBuf>,
    /// `armpose demo --json`, when the plan runs the demo.
    pub demo: Option<PathBuf>,
}

/// Runs `armpose paper`.
pub fn run(args: PaperArgs, threads: Option<usize>) -> anyhow::Result<()> {
    let plan = args.plan()?;
    let out = &args.out;
    // A run's own folder (it has steps/) is reused step by step; any other is the user's.
    if !out.join("steps").is_dir() {
        crate::output::refuse_existing(out, args.overwrite)?;
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let t0 = Instant::now();
    let mut runner = Runner::new(out, threads, args.fresh)?;
    eprintln!(
        "armpose paper ({} mode, seed {}) in {}: {} training frames, forests of {} trees",
        plan.mode,
        plan.seed,
        out.display(),
        plan.train_frames,
        plan.trees
    );
    let evals = run_steps(&plan, out, &mut runner)?;
    let page = page::write(
        &plan,
        out,
        &evals,
        runner.records(),
        t0.elapsed().as_secs_f64(),
    )?;
    eprintln!(
        "wrote {} in {:.1} min",
        page.display(),
        t0.elapsed().as_secs_f64() / 60.0
    );
    println!("{}", page.display());
    Ok(())
}

/// `OsString` arguments from anything printable.
fn os_args<I, S>(items: I) -> Vec<OsString>
where
    I: IntoIterator<Item = S>,
    S: Into<OsString>,
{
    items.into_iter().map(Into::into).collect()
}

/// Makes the datasets, forests and evaluations of the plan.
fn run_steps(plan: &Plan, out: &Path, runner: &mut Runner) -> anyhow::Result<Evaluations> {
    let data = out.join("datasets");
    let seed = plan.train_seed();
    let sets = [
        ("train", plan.train_frames, seed),
        ("val", plan.val_frames, seed + 1),
        ("test", plan.test_frames, seed + 2),
    ];
    eprintln!("datasets:");
    for (name, frames, s) in sets {
        let dir = data.join(name);
        let mut a = os_args(["synth", "--fps", "1", "--overwrite"]);
        a.extend(os_args(["--frames".to_string(), frames.to_string()]));
        a.extend(os_args(["--seed".to_string(), s.to_string()]));
        a.extend([OsString::from("--out"), dir.clone().into()]);
        runner.step(&format!("synth_{name}"), &a, &dir.join("manifest.json"))?;
    }
    let (train, val, test) = (data.join("train"), data.join("val"), data.join("test"));

    eprintln!("Fig. 6, the grid search of the minimum samples per leaf (validation set):");
    let mut grid = Vec::new();
    let mut best: Option<(f64, u32)> = None;
    for &leaf in &plan.leaf_sizes {
        let spec = ForestSpec {
            frames: plan.study_frames,
            leaf,
            weighted: true,
            background: true,
        };
        train_forest(plan, out, runner, &train, &spec)?;
        let report = evaluate(out, runner, &val, &spec, "val", &PAPER_INFERENCE, 0)?;
        // The largest F1; of equal ones the smallest leaf size (the first); an undefined F1 never.
        if let Some(f1) = page::Report::open(&report)?.mean_f1()
            && best.is_none_or(|(b, _)| f1 > b)
        {
            best = Some((f1, leaf));
        }
        grid.push((leaf, report));
    }
    let chosen_leaf = best.map_or(plan.leaf_sizes[0], |(_, l)| l);
    eprintln!("  chosen: {chosen_leaf} samples per leaf");

    let study = ForestSpec {
        frames: plan.study_frames,
        leaf: chosen_leaf,
        weighted: true,
        background: true,
    };
    let unweighted_spec = ForestSpec {
        weighted: false,
        ..study.clone()
    };
    let preseg_spec = ForestSpec {
        background: false,
        ..study.clone()
    };
    eprintln!("Figs. 7, 9 and 11: class weighting, pre-segmented depth (test set):");
    let test_eval = |runner: &mut Runner, spec: &ForestSpec| -> anyhow::Result<PathBuf> {
        train_forest(plan, out, runner, &train, spec)?;
        evaluate(out, runner, &test, spec, "test", &PAPER_INFERENCE, 2)
    };
    let study_report = test_eval(runner, &study)?;
    let unweighted = test_eval(runner, &unweighted_spec)?;
    let presegmented = test_eval(runner, &preseg_spec)?;
    eprintln!("Fig. 8, the training set's size (test set):");
    let mut sizes = Vec::new();
    for &n in &plan.sizes {
        let spec = ForestSpec {
            frames: n,
            ..study.clone()
        };
        sizes.push((n, test_eval(runner, &spec)?));
    }

    eprintln!("beyond the paper: this project's inference, the pose correction, the speed:");
    let study_ours = evaluate(out, runner, &test, &study, "test_ours", &[], 0)?;
    let shipped_dir = out.join("evals").join("test_shipped");
    let mut a = os_args(["eval", "--overwrite", "--overlays", "0", "--data"]);
    a.push(test.clone().into());
    a.extend([OsString::from("--out"), shipped_dir.clone().into()]);
    runner.step("eval_test_shipped", &a, &shipped_dir.join("report.json"))?;
    let shipped = shipped_dir.join("report.json");
    let mut sequences = Vec::new();
    for k in 0..plan.sequences {
        let name = format!("seq{k}");
        let dir = data.join(&name);
        let mut a = os_args([
            "synth",
            "--fps",
            "30",
            "--encoder-bias-deg",
            "3",
            "--overwrite",
        ]);
        a.extend(os_args([
            "--frames".to_string(),
            plan.sequence_frames.to_string(),
            "--seed".to_string(),
            (seed + 10 + k as u64).to_string(),
        ]));
        a.extend([OsString::from("--out"), dir.clone().into()]);
        runner.step(&format!("synth_{name}"), &a, &dir.join("manifest.json"))?;
        let eval_dir = out.join("evals").join(&name);
        let mut a = os_args([
            "eval",
            "--overwrite",
            "--sequence",
            "--stride",
            "2",
            "--overlays",
            "0",
            "--data",
        ]);
        a.push(dir.into());
        a.extend([OsString::from("--out"), eval_dir.clone().into()]);
        runner.step(&format!("eval_{name}"), &a, &eval_dir.join("report.json"))?;
        sequences.push(eval_dir.join("report.json"));
    }
    let demo = if plan.demo_seconds > 0.0 {
        // The default set replaying a held-out sequence at the sensor's 30 Hz.
        let replay = if plan.sequences > 0 {
            data.join("seq0")
        } else {
            test.clone()
        };
        let config = replay_config(out, &replay)?;
        let path = out.join("demo.json");
        let mut a = os_args([
            "demo".to_string(),
            "--seconds".to_string(),
            plan.demo_seconds.to_string(),
        ]);
        a.extend([OsString::from("--config"), config.into()]);
        a.extend([OsString::from("--json"), path.clone().into()]);
        runner.step("demo", &a, &path)?;
        Some(path)
    } else {
        None
    };
    Ok(Evaluations {
        grid,
        chosen_leaf,
        unweighted,
        study: study_report,
        presegmented,
        sizes,
        study_ours,
        shipped,
        sequences,
        demo,
    })
}

/// The default service set's config (its stages' threads and options) with a looping replay of
/// `data` at 30 Hz as the source, in its own namespace; written to the run's folder.
fn replay_config(out: &Path, data: &Path) -> anyhow::Result<PathBuf> {
    let mut cfg: toml::Table = toml::from_str(armpose::pipeline::config::DEFAULT_CONFIG)
        .context("reading the default pipeline config")?;
    cfg.insert("namespace".into(), "armpose-paper".into());
    let mut src = toml::Table::new();
    src.insert("kind".into(), "replay".into());
    let data = std::path::absolute(data).unwrap_or_else(|_| data.to_path_buf());
    src.insert("data".into(), data.display().to_string().into());
    src.insert("loop".into(), true.into());
    src.insert("rate_hz".into(), 30.0.into());
    cfg.insert("source".into(), src.into());
    let path = out.join("pipeline_30hz.toml");
    std::fs::write(&path, toml::to_string(&cfg)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Trains the forest `spec` on the first frames of `train` (a step named by the forest).
fn train_forest(
    plan: &Plan,
    out: &Path,
    runner: &mut Runner,
    train: &Path,
    spec: &ForestSpec,
) -> anyhow::Result<()> {
    let path = spec.path(out);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut a = os_args(["train", "--overwrite", "--data"]);
    a.push(train.into());
    a.extend(os_args([
        "--frames".to_string(),
        spec.frames.to_string(),
        "--min-samples-leaf".to_string(),
        spec.leaf.to_string(),
        "--trees".to_string(),
        plan.trees.to_string(),
        "--max-depth".to_string(),
        plan.max_depth.to_string(),
        "--seed".to_string(),
        plan.seed.to_string(),
    ]));
    if spec.weighted {
        a.push("--class-weighting".into());
    }
    if !spec.background {
        a.push("--no-background".into());
    }
    a.extend([OsString::from("--out"), path.clone().into()]);
    runner.step(&format!("train_{}", spec.stem()), &a, &path)
}

/// Evaluates forest `spec` on dataset `data` with extra eval options; the report's path.
fn evaluate(
    out: &Path,
    runner: &mut Runner,
    data: &Path,
    spec: &ForestSpec,
    set: &str,
    extra: &[&str],
    overlays: usize,
) -> anyhow::Result<PathBuf> {
    let name = format!("{set}_{}", spec.stem());
    let dir = out.join("evals").join(&name);
    let mut a = os_args(["eval", "--overwrite", "--data"]);
    a.push(data.into());
    a.extend([OsString::from("--forest"), spec.path(out).into()]);
    a.extend([OsString::from("--out"), dir.clone().into()]);
    a.extend(os_args(["--overlays".to_string(), overlays.to_string()]));
    a.extend(os_args(extra.iter().copied()));
    let report = dir.join("report.json");
    runner.step(&format!("eval_{name}"), &a, &report)?;
    Ok(report)
}
