//! The progress bar of the commands that work through a dataset's frames.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `n` frames: "{verb} [====>   ] 12/200 frames, eta ...".
pub fn frames_bar(n: u64, verb: &str) -> ProgressBar {
    let bar = ProgressBar::new(n);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} {verb} [{{bar:40}}] {{pos}}/{{len}} frames, {{per_sec}}, eta {{eta}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar
}
