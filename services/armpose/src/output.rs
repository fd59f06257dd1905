//! What a command writes: nothing a user made is replaced without `--overwrite`.

use std::path::Path;

/// Refuses `path` when it exists (a file, or a folder that holds anything), unless `overwrite`.
/// Called before the command's work starts, so that a refusal costs nothing.
pub fn refuse_existing(path: &Path, overwrite: bool) -> anyhow::Result<()> {
    if overwrite {
        return Ok(());
    }
    let taken = match std::fs::read_dir(path) {
        Ok(mut entries) => entries.next().is_some(),
        Err(_) => path.exists() || path.is_symlink(),
    };
    if taken {
        anyhow::bail!("{} exists; pass --overwrite to replace it", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::refuse_existing;

    #[test]
    fn a_file_or_a_folder_with_content_is_refused_unless_overwriting() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a.forest");
        assert!(refuse_existing(&file, false).is_ok(), "nothing there yet");
        std::fs::write(&file, b"mine").unwrap();
        let err = refuse_existing(&file, false).unwrap_err().to_string();
        assert!(
            err.contains("a.forest") && err.contains("--overwrite"),
            "{err}"
        );
        assert!(refuse_existing(&file, true).is_ok());
        let empty = dir.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        assert!(
            refuse_existing(&empty, false).is_ok(),
            "an empty folder holds nothing"
        );
        std::fs::write(empty.join("x"), b"").unwrap();
        assert!(refuse_existing(&empty, false).is_err());
    }
}
