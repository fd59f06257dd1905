//! The `armpose-kinematics` stage binary (see the library for what it does).

use clap::Parser;

#[global_allocator]
static ALLOC: armpose_stage::CountingAlloc = armpose_stage::CountingAlloc;

fn main() -> std::process::ExitCode {
    armpose_stage::main_with("kinematics", || {
        armpose_kinematics::run(armpose_kinematics::Args::parse())
    })
}
