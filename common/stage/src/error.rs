//! Exit codes and the error kinds that decide them.

use std::process::ExitCode;

/// Process exit codes of every stage, read by the launcher.
pub mod exit {
    /// Ended cleanly (Ctrl-C, SIGTERM, or the source's end).
    pub const OK: u8 = 0;
    /// A runtime failure: the launcher restarts the stage.
    pub const RUNTIME: u8 = 1;
    /// A configuration error (wrong robot, bad file, bad option): the launcher does not restart it.
    pub const CONFIG: u8 = 2;
}

/// A configuration error: restarting the stage would fail the same way.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

impl ConfigError {
    /// A configuration error with this message, as an `anyhow::Error`.
    #[expect(
        clippy::new_ret_no_self,
        reason = "every caller wants the anyhow::Error that main_with reads the exit code from"
    )]
    pub fn new(msg: impl Into<String>) -> anyhow::Error {
        anyhow::Error::new(ConfigError(msg.into()))
    }
}

/// Runs a stage's body with logging set up, and turns its result into the stage's exit code:
/// [`exit::CONFIG`] when the error chain holds a [`ConfigError`], [`exit::RUNTIME`] otherwise.
pub fn main_with(stage: &str, body: impl FnOnce() -> anyhow::Result<()>) -> ExitCode {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .try_init();
    let span = tracing::info_span!("stage", name = stage);
    let _enter = span.enter();
    match body() {
        Ok(()) => ExitCode::from(exit::OK),
        Err(e) => {
            let config = e.chain().any(|c| c.downcast_ref::<ConfigError>().is_some());
            tracing::error!("{stage}: {e:#}");
            if config {
                tracing::error!(
                    "{stage}: configuration error, exiting with code {}",
                    exit::CONFIG
                );
                ExitCode::from(exit::CONFIG)
            } else {
                ExitCode::from(exit::RUNTIME)
            }
        }
    }
}
