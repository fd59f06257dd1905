//! The forest file reader on any bytes: a forest or a typed error, never a panic or an
//! allocation of what the file merely claims.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.forest");
    let _ = armpose_forest::model_file::decode_header(data, path);
    let _ = armpose_forest::model_file::decode_embedded(data, path);
});
