//! The `armpose-vote` stage binary (see the library for what it does).

use clap::Parser;

fn main() -> std::process::ExitCode {
    armpose_stage::main_with("vote", || armpose_vote::run(armpose_vote::Args::parse()))
}
