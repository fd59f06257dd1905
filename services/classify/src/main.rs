//! The `armpose-classify` stage binary (see the library for what it does).

use clap::Parser;

#[global_allocator]
static ALLOC: armpose_stage::CountingAlloc = armpose_stage::CountingAlloc;

fn main() -> std::process::ExitCode {
    armpose_stage::main_with("classify", || {
        armpose_classify::run(armpose_classify::Args::parse())
    })
}
