//! The random decision forest of the paper: depth-difference features, breadth-first training with
//! Gini impurity, per-leaf 3D offset votes for the joints (mean-shift of the training offsets), a
//! compact model file, per-pixel inference, and mean-shift pooling of the votes into joint estimates.
//!
//! Classes: class 0 is background; class k + 1 is part k of the robot's part table. Label images use
//! the values of `armpose_robot::label` (0 no return, 1 background, 2 static robot body, 3 + k
//! part k).

pub mod classify;
pub mod depth;
pub mod error;
pub mod feature;
pub mod meanshift;
pub mod model;
pub mod model_file;
pub mod pieces;
pub mod skeleton;
pub mod train;
pub mod training_set;
pub mod vote;

pub use classify::{Classification, Classifier};
pub use error::ForestError;
pub use feature::{FeatureParams, Probe};
pub use model::{ClassTable, Forest, ForestHeader, Tree};
pub use skeleton::{SkeletonEstimator, SkeletonParams};
pub use train::{TrainParams, train_forest};
pub use training_set::{TrainingImage, TrainingSet};
pub use vote::{JointEstimate, VoteParams, Votes};

/// The forest's class indices (not the label image's values: those are `armpose_robot::label`).
pub mod class {
    /// The class index of background (no return, scene background, static robot body).
    pub const BACKGROUND: usize = 0;
    /// Part k is class `FIRST_PART + k`.
    pub const FIRST_PART: usize = 1;
}

/// The class of a dataset label value: background (no return, background, static robot body) is
/// class 0, part k is class k + 1.
#[inline]
pub fn class_of_label(label: u8) -> usize {
    use armpose_robot::label::FIRST_PART;
    if label >= FIRST_PART {
        (label - FIRST_PART) as usize + class::FIRST_PART
    } else {
        class::BACKGROUND
    }
}

/// The dataset label value of a class (background is 1).
#[inline]
pub fn label_of_class(class: usize) -> u8 {
    use armpose_robot::label;
    if class == class::BACKGROUND {
        label::BACKGROUND
    } else {
        (class - class::FIRST_PART) as u8 + label::FIRST_PART
    }
}
