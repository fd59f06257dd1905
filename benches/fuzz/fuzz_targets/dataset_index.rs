//! A dataset's manifest.json and frames.jsonl (split at the first NUL byte), opened as
//! `Dataset::open` opens a folder: a dataset or a typed error, never a panic.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;

/// One folder per fuzzing process, rewritten for every input.
fn folder() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("armpose-fuzz-dataset-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("a temporary folder");
        d
    })
}

fuzz_target!(|data: &[u8]| {
    let (manifest, frames) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    let dir = folder();
    std::fs::write(dir.join("manifest.json"), manifest).expect("writing manifest.json");
    std::fs::write(dir.join("frames.jsonl"), frames).expect("writing frames.jsonl");
    let _ = armpose_dataset::Dataset::open(dir);
});
