//! One launcher per namespace: `armpose up` (and `demo`) holds an exclusive lock on a file named
//! after its namespace for as long as it runs, with its PID in it. The kernel releases the lock
//! when the launcher dies however it dies, so a dead owner's lock never stands in the way.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::path::PathBuf;

use armpose_stage::ConfigError;

/// The held lock of a namespace (released when dropped or when the process ends).
#[derive(Debug)]
pub struct NamespaceOwner {
    _file: File,
    path: PathBuf,
}

impl NamespaceOwner {
    /// Takes the namespace, or fails with a configuration error naming it and its owner's PID.
    pub fn take(namespace: &str) -> anyhow::Result<NamespaceOwner> {
        let dir = lock_dir();
        std::fs::create_dir_all(&dir)
            .map_err(|e| anyhow::anyhow!("creating {}: {e}", dir.display()))?;
        let path = dir.join(format!("{}.lock", sanitize(namespace)));
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| anyhow::anyhow!("opening {}: {e}", path.display()))?;
        // SAFETY: flock on a file descriptor this process owns.
        let locked =
            unsafe { nix::libc::flock(file.as_raw_fd(), nix::libc::LOCK_EX | nix::libc::LOCK_NB) }
                == 0;
        if !locked {
            let mut owner = String::new();
            let _ = file.read_to_string(&mut owner);
            let owner = owner.trim();
            return Err(ConfigError::new(format!(
                "namespace '{namespace}' is in use by another launcher (PID {}; lock {}): stop it, \
                 or give this set another namespace (`namespace = \"...\"` in the config)",
                if owner.is_empty() { "unknown" } else { owner },
                path.display()
            )));
        }
        file.set_len(0)?;
        file.seek(SeekFrom::Start(0))?;
        writeln!(file, "{}", std::process::id())?;
        file.flush()?;
        Ok(NamespaceOwner { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }
}

/// Where the lock files live: private to this user.
fn lock_dir() -> PathBuf {
    // SAFETY: getuid cannot fail.
    let uid = unsafe { nix::libc::getuid() };
    std::env::temp_dir().join(format!("armpose-{uid}"))
}

/// A namespace as a file name.
fn sanitize(ns: &str) -> String {
    ns.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_namespace_has_one_owner_and_is_free_again_when_it_goes() {
        let ns = format!("owner-test-{}", std::process::id());
        let first = NamespaceOwner::take(&ns).unwrap();
        let second = NamespaceOwner::take(&ns).unwrap_err();
        let msg = format!("{second:#}");
        assert!(
            msg.contains(&ns) && msg.contains(&std::process::id().to_string()),
            "{msg}"
        );
        assert!(second.downcast_ref::<ConfigError>().is_some());
        let path = first.path().to_path_buf();
        drop(first);
        let again = NamespaceOwner::take(&ns).unwrap();
        drop(again);
        let _ = std::fs::remove_file(path);
    }
}
