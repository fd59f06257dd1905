//! The UDP receive buffer: a depth image arrives as a burst of datagrams, and what the socket
//! cannot hold is lost (a best-effort reader loses the image, a reliable one waits for repairs).

use std::sync::Once;

/// The receive buffer every UDP socket of the participant asks for (`SO_RCVBUF`).
pub const RECEIVE_BUFFER: usize = 8 << 20;

/// Where Linux keeps its per-socket ceiling of `SO_RCVBUF`.
const RMEM_MAX: &str = "/proc/sys/net/core/rmem_max";

/// The warning for a kernel that caps receive buffers at `rmem_max` bytes, below `wanted`.
pub(crate) fn advice(rmem_max: u64, wanted: usize) -> Option<String> {
    (rmem_max < wanted as u64).then(|| {
        format!(
            "the kernel caps UDP receive buffers at {rmem_max} bytes (net.core.rmem_max), below \
             the {wanted} the DDS participant asks for: bursts of large messages (depth images) \
             may be lost; raise the cap with `sysctl -w net.core.rmem_max={wanted}`"
        )
    })
}

/// Warns, once per process, when the kernel caps the receive buffer below [`RECEIVE_BUFFER`].
pub(crate) fn warn_if_capped() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let Ok(text) = std::fs::read_to_string(RMEM_MAX) else {
            return;
        };
        if let Some(line) = text
            .trim()
            .parse::<u64>()
            .ok()
            .and_then(|m| advice(m, RECEIVE_BUFFER))
        {
            tracing::warn!("{line}");
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_capped_buffer_is_reported_with_the_command_that_lifts_the_cap() {
        assert_eq!(advice(8 << 20, RECEIVE_BUFFER), None);
        assert_eq!(advice(16 << 20, RECEIVE_BUFFER), None);
        let line = advice(4_194_304, RECEIVE_BUFFER).unwrap();
        assert!(line.contains("at 4194304 bytes"), "{line}");
        assert!(
            line.ends_with("`sysctl -w net.core.rmem_max=8388608`"),
            "{line}"
        );
    }
}
