//! Corrupt and cut-short recordings give errors that name the file, never a panic: the MCAP
//! parser's own panics on such files are caught.

use std::path::Path;

use armpose_robot::Intrinsics;
use armpose_ros2::msg::{Header, Image};
use armpose_ros2::{Recording, RecordingWriter, convert};

/// Every message of `path`, or the first error.
fn read_all(path: &Path) -> Result<usize, String> {
    let rec = Recording::open(path).map_err(|e| e.to_string())?;
    let mut n = 0;
    for m in rec.messages(&[]).map_err(|e| e.to_string())? {
        m.map_err(|e| e.to_string())?;
        n += 1;
    }
    Ok(n)
}

/// Reading the committed input `tests/data/NAME` is an error that names it and says `why`, the
/// reason it is refused for: a part of the message besides the file's path (an empty `why`, which
/// any message holds, is refused).
fn assert_refused(name: &str, why: &str) {
    assert!(
        !why.trim().is_empty(),
        "name the reason {name} is refused for: an empty text matches every error"
    );
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name);
    let e = read_all(&path).unwrap_err();
    let message = e.replace(path.to_str().expect("a UTF-8 path"), "");
    assert!(
        e.contains(name) && message.contains(why),
        "{e}\n(expected it to name the file and say {why:?})"
    );
}

#[test]
#[should_panic(expected = "an empty text matches every error")]
fn the_reason_a_file_is_refused_for_must_be_named() {
    assert_refused("cut_short.mcap", "");
}

#[test]
fn a_recording_cut_short_in_a_chunk_is_an_error_naming_it() {
    // Found by fuzzing: a two-frame export cut at 64 KiB, inside its first zstd chunk, made the
    // parser panic ("capacity overflow").
    assert_refused("cut_short.mcap", "more than the chunk holds");
}

#[test]
fn a_chunk_that_claims_more_than_it_can_hold_is_refused_before_it_is_read() {
    // Found by fuzzing: a record in a chunk claiming exabytes made the parser's allocation
    // abort the process.
    assert_refused("huge_chunk.mcap", "more than the chunk holds");
}

#[test]
fn a_chunk_that_does_not_decompress_is_refused_before_it_is_read() {
    // Found by fuzzing: a corrupt zstd chunk kept the parser's decoder spinning. Its stream ends
    // far short of the size the chunk claims.
    assert_refused(
        "bad_zstd_chunk.mcap",
        "its data decompresses to 51435 bytes, not 8374507",
    );
}

#[test]
fn a_corrupt_chunk_cut_short_is_refused_before_it_is_read() {
    // Found by fuzzing: a cut chunk whose data is corrupt made the parser allocate exabytes.
    assert_refused("corrupt_cut_chunk.mcap", "its data does not decompress");
}

#[test]
fn a_chunk_in_the_summary_section_is_checked_too() {
    // Found by fuzzing: a 20 KB file whose footer points at a chunk whose compression name
    // claims 2.9 GB made the parser's summary reader allocate that before the file was refused.
    assert_refused(
        "summary_chunk_bomb.mcap",
        "claims a compression name of 2925334087 bytes",
    );
}

#[test]
fn a_record_whose_length_wraps_the_parser_around_is_refused() {
    // Found by fuzzing: a message index claiming 2^64 - 234 bytes sent the parser back into the
    // chunk before it, whose bytes read as a chunk of exabytes: its allocation aborted. (Its
    // chunk also decodes to more than its size, which is refused first.)
    assert_refused(
        "wrapping_record.mcap",
        "its data decompresses to more than 2173 bytes",
    );
    // The length alone, in a file written here: magic, a header, a record of 2^64 - 234 bytes.
    let mut bytes = b"\x89MCAP0\r\n".to_vec();
    bytes.push(0x01);
    bytes.extend(12u64.to_le_bytes());
    bytes.extend(4u32.to_le_bytes());
    bytes.extend(b"ros2");
    bytes.extend(0u32.to_le_bytes());
    bytes.push(0x07);
    bytes.extend((u64::MAX - 233).to_le_bytes());
    bytes.extend([0u8; 64]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wraps.mcap");
    std::fs::write(&path, bytes).unwrap();
    let e = read_all(&path).unwrap_err();
    assert!(
        e.contains("wraps.mcap") && e.contains("no recording is that long"),
        "{e}"
    );
}

#[test]
fn a_chunk_that_decompresses_to_more_than_its_size_is_refused() {
    // Found by fuzzing: a zstd chunk whose stream holds more than the chunk's uncompressed size
    // kept the parser's decoder spinning.
    assert_refused(
        "long_zstd_chunk.mcap",
        "its data decompresses to more than 3288 bytes",
    );
}

#[test]
fn a_recording_cut_anywhere_reads_or_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("whole.mcap");
    let camera = Intrinsics::xtion_scaled(160, 120);
    let mut w = RecordingWriter::create(&path).unwrap();
    let mut depth = w.channel::<Image>("/depth", false).unwrap();
    for i in 0..6u16 {
        let px: Vec<u16> = (0..camera.pixel_count() as u16).map(|p| p ^ i).collect();
        let img = convert::depth_image(Header::default(), camera.width, camera.height, &px);
        w.write(&mut depth, &img, u64::from(i) + 1).unwrap();
    }
    w.finish().unwrap();
    assert_eq!(read_all(&path), Ok(6));
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    for k in 1..40 {
        let at = bytes.len() * k / 40;
        std::fs::write(&cut, &bytes[..at]).unwrap();
        match read_all(&cut) {
            Ok(n) => assert!(n <= 6, "cut at {at}: {n} messages"),
            Err(e) => assert!(e.contains("cut.mcap"), "cut at {at}: {e}"),
        }
    }
}
