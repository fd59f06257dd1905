//! The `armpose-vote` stage binary (see the library for what it does).

use clap::Parser;

#[global_allocator]
static ALLOC: armpose_stage::CountingAlloc = armpose_stage::CountingAlloc;

fn main() -> std::process::ExitCode {
    armpose_stage::main_with("vote", || armpose_vote::run(armpose_vote::Args::parse()))
}
