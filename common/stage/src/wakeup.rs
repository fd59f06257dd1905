//! A hold on the CPUs' wake-up latency (Linux PM QoS, `/dev/cpu_dma_latency`): while it is held,
//! idle CPUs stay in idle states that wake within the asked time, so that a stage that sleeps
//! until its input arrives is running again within microseconds instead of the deep-idle exit
//! latency (50-100 us on a virtual machine). Real-time robot set-ups do the same; it costs power,
//! not CPU time of any process: an idle core polls instead of halting.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The kernel's PM QoS device for the CPUs' wake-up latency.
pub const CPU_DMA_LATENCY: &str = "/dev/cpu_dma_latency";

/// Why the hold could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum WakeupError {
    /// The device could not be opened (not Linux, no permission: it needs root or a udev rule).
    #[error("opening {path} for the CPU wake-up latency: {source}")]
    Open {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The request could not be written.
    #[error("writing {us} us to {path}: {source}")]
    Write {
        path: PathBuf,
        us: u32,
        #[source]
        source: std::io::Error,
    },
}

/// Holds the CPUs at a wake-up latency of at most [`WakeupHold::us`] microseconds until dropped
/// (the kernel drops the request when the file closes, also when the process dies).
#[derive(Debug)]
pub struct WakeupHold {
    _file: File,
    us: u32,
}

impl WakeupHold {
    /// Asks that idle CPUs wake within `us` microseconds (0: they only poll), through
    /// [`CPU_DMA_LATENCY`].
    pub fn request(us: u32) -> Result<WakeupHold, WakeupError> {
        Self::request_at(Path::new(CPU_DMA_LATENCY), us)
    }

    /// [`WakeupHold::request`] through another PM QoS device file (tests, other QoS classes).
    pub fn request_at(path: &Path, us: u32) -> Result<WakeupHold, WakeupError> {
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|source| WakeupError::Open {
                path: path.to_path_buf(),
                source,
            })?;
        // The device takes the latency as a native-endian s32.
        let value = i32::try_from(us).unwrap_or(i32::MAX);
        file.write_all(&value.to_ne_bytes())
            .map_err(|source| WakeupError::Write {
                path: path.to_path_buf(),
                us,
                source,
            })?;
        Ok(WakeupHold { _file: file, us })
    }

    /// The latency asked for, microseconds.
    pub fn us(&self) -> u32 {
        self.us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_the_latency_as_an_s32_and_names_a_missing_device() {
        let dir = std::env::temp_dir().join(format!("armpose-wakeup-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let dev = dir.join("qos");
        std::fs::write(&dev, b"").unwrap();
        let hold = WakeupHold::request_at(&dev, 20).unwrap();
        assert_eq!(hold.us(), 20);
        assert_eq!(std::fs::read(&dev).unwrap(), 20i32.to_ne_bytes());
        let missing = dir.join("none");
        let err = WakeupHold::request_at(&missing, 0).unwrap_err();
        assert!(matches!(err, WakeupError::Open { .. }));
        assert!(err.to_string().contains("none"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
