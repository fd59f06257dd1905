//! A pipeline config file, loaded as `armpose up --config` loads it and turned into every stage's
//! command line: a config or a typed error, never a panic.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use armpose::pipeline::PipelineConfig;
use armpose_messages::StageId;
use libfuzzer_sys::fuzz_target;

/// One file per fuzzing process, rewritten for every input.
fn file() -> &'static PathBuf {
    static FILE: OnceLock<PathBuf> = OnceLock::new();
    FILE.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("armpose-fuzz-pipeline-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("a temporary folder");
        d.join("pipeline.toml")
    })
}

fuzz_target!(|data: &[u8]| {
    let path = file();
    std::fs::write(path, data).expect("writing pipeline.toml");
    if let Ok(cfg) = PipelineConfig::load(Some(path)) {
        for stage in StageId::ALL {
            let _ = cfg.command(stage, std::path::Path::new("armpose"));
        }
    }
});
