//! `armpose up`: starts the whole service set from one config file and supervises it.

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;

use armpose::pipeline::{PipelineConfig, ServeOptions, serve};

/// Arguments of `armpose up`.
#[derive(Args)]
pub struct UpArgs {
    /// The pipeline config (TOML); default: models/pipeline.toml (live synthetic source on the
    /// default robot and forest).
    #[arg(long)]
    config: Option<PathBuf>,
    /// End after this many seconds (default: run until Ctrl-C).
    #[arg(long)]
    seconds: Option<f64>,
    /// Print the effective config and exit.
    #[arg(long)]
    print_config: bool,
}

pub fn run(args: UpArgs) -> anyhow::Result<()> {
    let cfg = PipelineConfig::load(args.config.as_deref())?;
    if args.print_config {
        println!("{}", toml::to_string_pretty(&cfg)?);
        return Ok(());
    }
    let opts = ServeOptions {
        duration: args.seconds.map(Duration::from_secs_f64),
        child_env: Vec::new(),
        status: true,
        max_poses: None,
    };
    let summary = serve(&cfg, &opts, |_, _| {}, |_| {})?;
    eprintln!("{}", summary.stats.line());
    for (stage, n) in summary.restarts.iter().filter(|(_, n)| *n > 0) {
        eprintln!("{stage} was restarted {n} time(s)");
    }
    summary.check()?;
    Ok(())
}
