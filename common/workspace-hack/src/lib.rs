//! Holds no code: its dependencies' features make every build of the workspace resolve the
//! same features (see Cargo.toml), so the README's two commands share one build.
