//! `armpose`: the command line of the armpose pose-estimation pipeline.

mod bridge;
mod demo;
mod echo;
mod eval;
mod export;
mod frame_tap;
mod output;
mod paper;
mod pose_scoring;
mod progress;
mod record;
mod record_mcap;
mod robot_arg;
mod synth;
mod train;
mod tune;
mod up;
mod view;

use clap::{Parser, Subcommand};

/// Counts allocations, so that the stages run by this binary can report theirs per frame.
#[global_allocator]
static ALLOC: armpose_stage::CountingAlloc = armpose_stage::CountingAlloc;

/// Marker-less robot arm pose estimation from a single depth image.
#[derive(Parser)]
#[command(name = "armpose", version, about)]
struct Cli {
    /// Worker threads for parallel work (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    /// Let a robot's mesh paths lead out of its folders with `..` (refused by default, so that a
    /// description cannot open files elsewhere); the stages started from here inherit it.
    #[arg(long, global = true)]
    allow_outside_meshes: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a labelled synthetic depth dataset of a robot from its URDF.
    Synth(synth::SynthArgs),
    /// Train a random decision forest (parts and joint votes) on synthetic datasets.
    Train(train::TrainArgs),
    /// Evaluate a forest on a dataset as the paper does: per-part F1, per-joint AP, mAP curve.
    Eval(eval::EvalArgs),
    /// Choose per joint the longest vote cast at run time, on a validation set; writes the forest.
    TuneVotes(tune::TuneArgs),
    /// Start the whole service set (capture, classify, vote, kinematics) from one config file.
    Up(up::UpArgs),
    /// The main job: run the default service set for a while and print latency and pose errors.
    Demo(demo::DemoArgs),
    /// Print a topic's messages.
    Echo(echo::EchoArgs),
    /// Write the live topics as a dataset directory, or as a ROS 2 recording (MCAP).
    Record(record::RecordArgs),
    /// Write a dataset as a ROS 2 recording (MCAP) that `--source mcap` replays.
    Export(export::ExportArgs),
    /// The paper's experiments in one command: datasets, forests, evaluations and one page.
    Paper(paper::PaperArgs),
    /// Serve the live topics to Foxglove (WebSocket on 127.0.0.1:8765).
    View(view::ViewArgs),
    /// Publish the live topics elsewhere: `bridge ros2` on a ROS 2 graph (DDS).
    #[command(subcommand)]
    Bridge(bridge::BridgeCommand),
    /// Run one stage of the pipeline in this process (what the launcher starts by default; the
    /// same as the `armpose-<stage>` binaries).
    #[command(subcommand)]
    Stage(StageCommand),
}

/// The pipeline's stages.
#[derive(Subcommand)]
enum StageCommand {
    /// The source: replay a dataset or render the robot live.
    Capture(armpose_capture::Args),
    /// Per-pixel part classification and joint votes.
    Classify(armpose_classify::Args),
    /// Mean-shift of the votes into joint estimates.
    Vote(armpose_vote::Args),
    /// Kinematic correction of the encoder pose.
    Kinematics(armpose_kinematics::Args),
}

/// What is logged unless RUST_LOG says otherwise: info, but nothing of the DDS crates (`bridge
/// ros2`, the ROS 2 source), which log routine traffic as warnings; the bridge reports what
/// happens on the graph itself.
const LOG: &str = "info,rustdds=off,ros2_client=error";

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| LOG.into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    if cli.allow_outside_meshes {
        // SAFETY: no other thread runs yet (logging set-up starts none).
        unsafe { std::env::set_var(armpose_robot::ALLOW_OUTSIDE_MESHES_ENV, "1") };
    }
    if let Command::Stage(stage) = cli.command {
        return match stage {
            StageCommand::Capture(a) => {
                armpose_stage::main_with("capture", || armpose_capture::run(a))
            }
            StageCommand::Classify(a) => {
                armpose_stage::main_with("classify", || armpose_classify::run(a))
            }
            StageCommand::Vote(a) => armpose_stage::main_with("vote", || armpose_vote::run(a)),
            StageCommand::Kinematics(a) => {
                armpose_stage::main_with("kinematics", || armpose_kinematics::run(a))
            }
        };
    }
    if let Some(n) = cli.threads
        && let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
    {
        eprintln!("error: cannot set up {n} threads: {e}");
        return std::process::ExitCode::from(2);
    }
    let result = match cli.command {
        Command::Synth(args) => synth::run(args),
        Command::Train(args) => train::run(args),
        Command::Eval(args) => eval::run(args),
        Command::TuneVotes(args) => tune::run(args),
        Command::Up(args) => up::run(args),
        Command::Demo(args) => demo::run(args),
        Command::Echo(args) => echo::run(args),
        Command::Record(args) => record::run(args),
        Command::Export(args) => export::run(args),
        Command::Paper(args) => paper::run(args, cli.threads),
        Command::View(args) => view::run(args),
        Command::Bridge(command) => bridge::run(command),
        Command::Stage(_) => unreachable!("handled above"),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            // A configuration error (a namespace in use, a bad option a stage refused) is 2, as
            // for the stages; anything else 1.
            let config = e
                .chain()
                .any(|c| c.downcast_ref::<armpose_stage::ConfigError>().is_some());
            std::process::ExitCode::from(if config {
                armpose_stage::exit::CONFIG
            } else {
                armpose_stage::exit::RUNTIME
            })
        }
    }
}
