//! Training data: depth images with their sampled pixels and the joints' true 3D positions.

use std::path::PathBuf;

use armpose_dataset::{Dataset, Intrinsics};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::error::ForestError;
use crate::model::ClassTable;

/// A pixel chosen for training.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PixelSample {
    pub x: u16,
    pub y: u16,
    pub class: u8,
}

/// One training image: depth, the sampled pixels, and each joint's true position in the camera frame.
#[derive(Debug, Clone)]
pub struct TrainingImage {
    pub depth_mm: Vec<u16>,
    pub samples: Vec<PixelSample>,
    pub joints: Vec<Option<[f32; 3]>>,
}

/// Which images, and how many pixels of each, to sample.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sampling {
    pub foreground: u32,
    pub background: u32,
    pub seed: u64,
    /// Only the first this many frames of each dataset (`None`: all of them).
    #[serde(default)]
    pub frames_per_dataset: Option<usize>,
    /// Pre-segmented data (the paper's second model): the depth of every pixel whose true label is
    /// background is cleared, so that the features see the robot only.
    #[serde(default)]
    pub presegment: bool,
    /// Share the foreground pixels equally among the parts in view (a part with fewer pixels
    /// gives its unused share to the others) instead of drawing them uniformly, where the large
    /// near parts take most of them.
    #[serde(default)]
    pub balanced_parts: bool,
}

impl Sampling {
    /// How many frames of a dataset of `len` frames are used.
    pub fn frames_of(&self, len: usize) -> usize {
        self.frames_per_dataset.map_or(len, |n| n.min(len))
    }
}

/// Clears the depth of every pixel whose true label is background: the robot alone, as pre-segmented
/// data shows it.
pub fn presegment(depth_mm: &mut [u16], labels: &[u8]) {
    for (d, &l) in depth_mm.iter_mut().zip(labels) {
        if crate::class_of_label(l) == crate::class::BACKGROUND {
            *d = 0;
        }
    }
}

/// The images a forest is trained on.
#[derive(Debug, Clone)]
pub struct TrainingSet {
    pub camera: Intrinsics,
    pub classes: ClassTable,
    pub images: Vec<TrainingImage>,
    /// Frames that could not be read, with the reason (reported, not silently dropped).
    pub skipped: Vec<String>,
}

/// Samples up to `sampling.foreground` part pixels and `sampling.background` background pixels
/// (valid depth only) of one image, in scan order.
pub fn sample_pixels(
    width: u32,
    depth: &[u16],
    labels: &[u8],
    sampling: &Sampling,
    rng: &mut ChaCha8Rng,
) -> Vec<PixelSample> {
    let mut fgs = Vec::new();
    let mut bgs = Vec::new();
    for (i, (&d, &l)) in depth.iter().zip(labels).enumerate() {
        if d == 0 {
            continue;
        }
        let s = PixelSample {
            x: (i % width as usize) as u16,
            y: (i / width as usize) as u16,
            class: crate::class_of_label(l) as u8,
        };
        if s.class as usize == crate::class::BACKGROUND {
            bgs.push(s)
        } else {
            fgs.push(s)
        }
    }
    fgs.shuffle(rng);
    bgs.shuffle(rng);
    if sampling.balanced_parts {
        balance_parts(&mut fgs, sampling.foreground as usize);
    } else {
        fgs.truncate(sampling.foreground as usize);
    }
    bgs.truncate(sampling.background as usize);
    fgs.extend(bgs);
    fgs.sort_by_key(|s| (s.y, s.x));
    fgs
}

/// Keeps at most `n` of the (shuffled) `samples`, sharing them equally among their classes; a
/// class with fewer than its share keeps all it has and the rest is shared among the others.
fn balance_parts(samples: &mut Vec<PixelSample>, n: usize) {
    if samples.len() <= n {
        return;
    }
    // Stable: each class keeps its shuffled order.
    samples.sort_by_key(|s| s.class);
    let mut runs: Vec<(usize, usize)> = Vec::new(); // (start, len) per class
    for (i, s) in samples.iter().enumerate() {
        match runs.last_mut() {
            Some((start, len)) if samples[*start].class == s.class => *len += 1,
            _ => runs.push((i, 1)),
        }
    }
    // Water-filling, smallest class first.
    let mut order: Vec<usize> = (0..runs.len()).collect();
    order.sort_by_key(|&r| runs[r].1);
    let mut take = vec![0; runs.len()];
    let mut left = n;
    for (k, &r) in order.iter().enumerate() {
        let share = left / (order.len() - k);
        take[r] = runs[r].1.min(share);
        left -= take[r];
    }
    let mut kept = Vec::with_capacity(n);
    for (r, &(start, _)) in runs.iter().enumerate() {
        kept.extend_from_slice(&samples[start..start + take[r]]);
    }
    *samples = kept;
}

impl TrainingSet {
    /// Reads datasets of the robot (`name`, `hash`), sampling pixels per image. Frames that fail to
    /// read are listed in `skipped`; a dataset of another robot is an error.
    pub fn load(
        dirs: &[PathBuf],
        classes: ClassTable,
        robot: (&str, &str),
        sampling: Sampling,
        progress: &(dyn Fn(usize, usize) + Sync),
    ) -> Result<TrainingSet, ForestError> {
        let mut camera: Option<Intrinsics> = None;
        let mut images = Vec::new();
        let mut skipped = Vec::new();
        let datasets: Vec<Dataset> = dirs.iter().map(Dataset::open).collect::<Result<_, _>>()?;
        let total: usize = datasets.iter().map(|d| sampling.frames_of(d.len())).sum();
        let done = std::sync::atomic::AtomicUsize::new(0);
        for (di, ds) in datasets.iter().enumerate() {
            ds.check_robot(robot.0, robot.1)?;
            let m = ds.manifest();
            if !m.has_labels || !m.has_truth {
                return Err(ForestError::Data(format!(
                    "{}: training needs labels and ground truth",
                    ds.dir().display()
                )));
            }
            let c = m.camera;
            match camera {
                None => camera = Some(c),
                Some(prev) if prev != c => {
                    return Err(ForestError::Data(format!(
                        "{}: camera {c:?} differs from the first dataset's {prev:?}",
                        ds.dir().display()
                    )));
                }
                _ => {}
            }
            let results: Vec<Result<TrainingImage, String>> = (0..sampling.frames_of(ds.len()))
                .into_par_iter()
                .map(|i| {
                    let mut f = ds.frame(i).map_err(|e| e.to_string())?;
                    let labels = f.labels.ok_or_else(|| {
                        format!("{}: frame {i} has no labels", ds.dir().display())
                    })?;
                    if sampling.presegment {
                        presegment(&mut f.depth_mm, &labels);
                    }
                    let truth = f
                        .record
                        .truth
                        .ok_or_else(|| format!("{}: frame {i} has no truth", ds.dir().display()))?;
                    let mut rng = ChaCha8Rng::seed_from_u64(sampling.seed);
                    rng.set_stream(((di as u64) << 32) | i as u64);
                    let samples = sample_pixels(c.width, &f.depth_mm, &labels, &sampling, &mut rng);
                    let joints = classes
                        .joint_names
                        .iter()
                        .map(|n| {
                            truth
                                .joint_positions
                                .get(n)
                                .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                        })
                        .collect();
                    let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                    progress(n, total);
                    Ok(TrainingImage {
                        depth_mm: f.depth_mm,
                        samples,
                        joints,
                    })
                })
                .collect();
            for r in results {
                match r {
                    Ok(img) => images.push(img),
                    Err(e) => {
                        tracing::warn!("skipping a frame: {e}");
                        skipped.push(e);
                    }
                }
            }
        }
        let camera = camera.ok_or_else(|| ForestError::Data("no dataset given".into()))?;
        if images.is_empty() {
            return Err(ForestError::Data("no readable training frame".into()));
        }
        Ok(TrainingSet {
            camera,
            classes,
            images,
            skipped,
        })
    }

    /// Total sampled pixels.
    pub fn n_samples(&self) -> usize {
        self.images.iter().map(|i| i.samples.len()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balanced_sampling_shares_the_pixels_among_the_parts_and_gives_a_small_parts_rest_away() {
        // A 100 x 10 image: part 3 covers 900 pixels, part 4 covers 90, part 5 covers 10.
        let width = 100;
        let labels: Vec<u8> = (0..1000)
            .map(|i| {
                crate::label_of_class(if i < 900 {
                    3
                } else if i < 990 {
                    4
                } else {
                    5
                })
            })
            .collect();
        let depth = vec![1000u16; 1000];
        let count = |samples: &[PixelSample], class: u8| {
            samples.iter().filter(|s| s.class == class).count()
        };
        let mut sampling = Sampling {
            foreground: 150,
            background: 0,
            seed: 1,
            frames_per_dataset: None,
            presegment: false,
            balanced_parts: true,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let s = sample_pixels(width, &depth, &labels, &sampling, &mut rng);
        // Shares of 50: part 5 keeps its 10, the other two share the remaining 140.
        assert_eq!((count(&s, 3), count(&s, 4), count(&s, 5)), (70, 70, 10));
        assert!(s.windows(2).all(|w| (w[0].y, w[0].x) < (w[1].y, w[1].x)));
        // Uniform sampling gives the large part most of them.
        sampling.balanced_parts = false;
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let u = sample_pixels(width, &depth, &labels, &sampling, &mut rng);
        assert_eq!(u.len(), 150);
        assert!(count(&u, 3) > 110, "{}", count(&u, 3));
    }
}
