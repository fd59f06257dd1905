//! What `armpose paper` makes: the datasets, the forests and the evaluations behind each figure,
//! for the quick and the full mode.

use std::path::{Path, PathBuf};

use anyhow::bail;

/// The sizes of one run of the paper's experiments.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Plan {
    /// "quick" or "full".
    pub mode: &'static str,
    /// Seed of the datasets (training, validation, test and sequences are seeds apart).
    pub seed: u64,
    /// Frames of the training dataset: the largest training-set size.
    pub train_frames: usize,
    /// Frames of the validation dataset (Fig. 6's grid search).
    pub val_frames: usize,
    /// Frames of the test dataset (every other figure).
    pub test_frames: usize,
    /// Training frames of the forests of Figs. 6, 7, 9 and 11.
    pub study_frames: usize,
    /// Fig. 8: training-set sizes.
    pub sizes: Vec<usize>,
    /// Fig. 6: minimum samples per leaf.
    pub leaf_sizes: Vec<u32>,
    /// Trees per forest.
    pub trees: u32,
    /// Depth of the trees at most.
    pub max_depth: u32,
    /// Beyond the paper: held-out 30 Hz sequences scored by `eval --sequence`.
    pub sequences: usize,
    /// Frames per sequence.
    pub sequence_frames: usize,
    /// Beyond the paper: seconds of the live service set (`armpose demo`).
    pub demo_seconds: f64,
}

impl Plan {
    /// A first look in minutes: small sets and forests.
    pub fn quick(seed: u64) -> Self {
        Plan {
            mode: "quick",
            seed,
            train_frames: 300,
            val_frames: 40,
            test_frames: 60,
            study_frames: 150,
            sizes: vec![50, 100, 150, 300],
            leaf_sizes: vec![5, 10, 15, 25, 50, 100],
            trees: 5,
            max_depth: 20,
            sequences: 1,
            sequence_frames: 150,
            demo_seconds: 15.0,
        }
    }

    /// The documented run: thousands of training images, the paper's forest parameters.
    pub fn full(seed: u64) -> Self {
        Plan {
            mode: "full",
            seed,
            train_frames: 2700,
            val_frames: 100,
            test_frames: 200,
            study_frames: 600,
            sizes: vec![300, 600, 1350, 2700],
            leaf_sizes: vec![5, 10, 15, 25, 50, 100],
            trees: 5,
            max_depth: 20,
            sequences: 2,
            sequence_frames: 300,
            demo_seconds: 40.0,
        }
    }

    /// Refuses sizes that cannot make every figure.
    pub fn check(&self) -> anyhow::Result<()> {
        if self.leaf_sizes.len() < 2 || self.leaf_sizes.contains(&0) {
            bail!("--leaf-sizes needs at least two values, each at least 1");
        }
        if self.sizes.len() < 2 || self.sizes.contains(&0) {
            bail!("--sizes needs at least two training-set sizes, each at least 1");
        }
        if let Some(&big) = self.sizes.iter().max()
            && big > self.train_frames
        {
            bail!(
                "training-set size {big} is more than the training dataset's {} frames (--train-frames)",
                self.train_frames
            );
        }
        if self.study_frames == 0 || self.study_frames > self.train_frames {
            bail!(
                "--study-frames must be 1 to the training dataset's {} frames",
                self.train_frames
            );
        }
        if self.val_frames == 0 || self.test_frames == 0 {
            bail!("--val-frames and --test-frames must be at least 1");
        }
        if self.trees == 0 || self.max_depth == 0 {
            bail!("--trees and --max-depth must be at least 1");
        }
        if self.sequences > 0 && self.sequence_frames < 2 {
            bail!("--sequence-frames must be at least 2");
        }
        if !self.demo_seconds.is_finite() || self.demo_seconds < 0.0 {
            bail!("--demo-seconds must be 0 (no demo) or more");
        }
        Ok(())
    }

    /// The seed of the training dataset; validation, test and sequences follow it.
    pub fn train_seed(&self) -> u64 {
        self.seed.wrapping_mul(1000).wrapping_add(11)
    }
}

/// One forest of the study, named by what it was trained with.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct ForestSpec {
    /// Training frames (the first this many of the training dataset).
    pub frames: usize,
    /// Minimum samples per leaf.
    pub leaf: u32,
    /// Classes weighted by inverse frequency.
    pub weighted: bool,
    /// With a background class on raw depth (else trained on pre-segmented depth).
    pub background: bool,
}

impl ForestSpec {
    /// The forest's file name stem, e.g. `n600_leaf15_weighted_background`.
    pub fn stem(&self) -> String {
        format!(
            "n{}_leaf{}_{}_{}",
            self.frames,
            self.leaf,
            if self.weighted {
                "weighted"
            } else {
                "unweighted"
            },
            if self.background {
                "background"
            } else {
                "presegmented"
            }
        )
    }

    /// Where the forest is written under the run's folder.
    pub fn path(&self, out: &Path) -> PathBuf {
        out.join("forests").join(format!("{}.forest", self.stem()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_modes_make_every_figure() {
        for p in [Plan::quick(1), Plan::full(1)] {
            p.check().unwrap();
            assert!(p.leaf_sizes.len() >= 5, "Fig. 6 needs at least 5 values");
            assert_eq!(p.leaf_sizes.first(), Some(&5));
            assert_eq!(p.leaf_sizes.last(), Some(&100));
            assert!(p.sizes.len() >= 4, "Fig. 8 needs at least 4 sizes");
            assert!(p.sizes.contains(&p.study_frames));
        }
        assert!(Plan::full(1).sizes.last() >= Some(&2000));
    }

    #[test]
    fn plans_that_cannot_make_a_figure_are_refused_naming_the_option() {
        let refused = |edit: fn(&mut Plan), option: &str| {
            let mut p = Plan::quick(1);
            edit(&mut p);
            let e = p.check().unwrap_err().to_string();
            assert!(e.contains(option), "{e}");
        };
        refused(|p| p.sizes = vec![50, 5000], "--train-frames");
        refused(|p| p.sizes = vec![50], "--sizes");
        refused(|p| p.leaf_sizes = vec![0, 5], "--leaf-sizes");
        refused(|p| p.study_frames = 0, "--study-frames");
        refused(|p| p.test_frames = 0, "--test-frames");
        refused(|p| p.demo_seconds = f64::NAN, "--demo-seconds");
    }

    #[test]
    fn forests_are_named_by_what_they_were_trained_with() {
        let spec = ForestSpec {
            frames: 600,
            leaf: 15,
            weighted: false,
            background: false,
        };
        assert_eq!(spec.stem(), "n600_leaf15_unweighted_presegmented");
        assert_eq!(
            spec.path(Path::new("out")),
            Path::new("out/forests/n600_leaf15_unweighted_presegmented.forest")
        );
    }
}
