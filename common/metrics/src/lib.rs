//! Evaluation of pose estimation: per-part pixel classification scores, per-joint average
//! precision of joint proposals (Shotton et al., CVPR 2011), and PNG figures.
//!
//! - [`confusion`]: the pixel confusion matrix of part labels.
//! - [`parts`]: per-part precision / recall / F1 and their mean.
//! - [`ap`]: per-joint average precision and mean AP against the distance threshold.
//! - [`plots`]: bar and line charts (PNG, embedded font, no system libraries).
//! - [`overlay`]: depth | true labels | predicted labels side by side (PNG).
//! - [`machine`]: the machine a result was measured on.
//!
//! Undefined values (a class that never occurs, a joint never visible) are `None`, never NaN,
//! so every result serialises to JSON.

#![warn(missing_docs)]

pub mod ap;
pub mod confusion;
pub mod error;
mod font;
pub mod machine;
pub mod overlay;
pub mod parts;
pub mod plots;
mod png_out;
pub mod pose_error;
pub mod stats;

pub use ap::{
    JointFrame, MIN_VISIBLE_PIXELS, average_precision, default_thresholds, map_curve,
    precision_recall,
};
pub use confusion::Confusion;
pub use error::MetricsError;
pub use overlay::{PANEL_GAP, label_colour, label_overlay_png};
pub use parts::{PartScore, mean_f1, part_scores};
pub use plots::{BAR_CHART_SIZE, LINE_CHART_SIZE, bar_chart, grouped_bar_chart, line_chart};
pub use pose_error::{JointErrorRow, PoseErrors};
