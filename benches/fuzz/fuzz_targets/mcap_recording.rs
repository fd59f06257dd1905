//! A ROS 2 recording (MCAP bytes), opened for replay as `--source mcap` opens it against the
//! default robot and played through once: frames or typed errors, never a panic.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use armpose_capture::mcap_source::{McapSource, McapTopics};
use libfuzzer_sys::fuzz_target;

/// One file per fuzzing process, rewritten for every input.
fn file() -> &'static PathBuf {
    static FILE: OnceLock<PathBuf> = OnceLock::new();
    FILE.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("armpose-fuzz-mcap-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("a temporary folder");
        d.join("recording.mcap")
    })
}

fn robot() -> &'static armpose_robot::Robot {
    static ROBOT: OnceLock<armpose_robot::Robot> = OnceLock::new();
    ROBOT.get_or_init(|| armpose_models::default_robot().expect("the default robot"))
}

fuzz_target!(
    init: {
        // The MCAP parser panics on some corrupt files; armpose catches those panics and reports
        // an error. libFuzzer's hook aborts on every panic, so it is kept for all other panics.
        let abort = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !armpose_ros2::read::in_guarded_read() {
                abort(info);
            }
        }));
    },
    |data: &[u8]| {
        let path = file();
        std::fs::write(path, data).expect("writing recording.mcap");
        if let Ok(source) = McapSource::open(path, &McapTopics::default(), robot()) {
            let _ = source.for_each_frame(|_| true);
        }
    }
);
