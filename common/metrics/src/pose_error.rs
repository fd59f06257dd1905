//! Joint-angle and joint-position errors of a corrected pose against the truth, beside the errors
//! of the raw encoders (beyond the paper: how much the kinematic correction helps).

use serde::Serialize;

/// Per-frame errors collected per joint, before (encoders) and after (corrected).
#[derive(Debug, Clone)]
pub struct PoseErrors {
    angle_names: Vec<String>,
    point_names: Vec<String>,
    angle_before: Vec<Vec<f64>>,
    angle_after: Vec<Vec<f64>>,
    point_before: Vec<Vec<f64>>,
    point_after: Vec<Vec<f64>>,
}

/// One joint's median errors over the frames.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointErrorRow {
    /// The joint.
    pub name: String,
    /// Median error of the encoders (radians for angles, metres for positions).
    pub before: f64,
    /// Median error of the corrected pose.
    pub after: f64,
    /// Frames counted.
    pub frames: usize,
}

impl PoseErrors {
    /// Errors of the joints with these angle names (actuated joints) and point names (estimated
    /// joints).
    pub fn new(angle_names: Vec<String>, point_names: Vec<String>) -> Self {
        let (na, np) = (angle_names.len(), point_names.len());
        PoseErrors {
            angle_names,
            point_names,
            angle_before: vec![Vec::new(); na],
            angle_after: vec![Vec::new(); na],
            point_before: vec![Vec::new(); np],
            point_after: vec![Vec::new(); np],
        }
    }

    /// Adds a frame: encoder, corrected and true angles; encoder-pose, corrected-pose and true
    /// joint positions (same frame, metres). Non-finite values are not counted.
    #[allow(clippy::too_many_arguments)]
    pub fn add(
        &mut self,
        encoders: &[f64],
        corrected: &[f64],
        truth: &[f64],
        encoder_points: &[[f64; 3]],
        corrected_points: &[[f64; 3]],
        true_points: &[[f64; 3]],
    ) {
        for j in 0..self.angle_names.len() {
            let (Some(&e), Some(&c), Some(&t)) = (encoders.get(j), corrected.get(j), truth.get(j))
            else {
                continue;
            };
            if e.is_finite() && c.is_finite() && t.is_finite() {
                self.angle_before[j].push(angle_diff(e, t).abs());
                self.angle_after[j].push(angle_diff(c, t).abs());
            }
        }
        for j in 0..self.point_names.len() {
            let (Some(e), Some(c), Some(t)) = (
                encoder_points.get(j),
                corrected_points.get(j),
                true_points.get(j),
            ) else {
                continue;
            };
            let (de, dc) = (dist(e, t), dist(c, t));
            if de.is_finite() && dc.is_finite() {
                self.point_before[j].push(de);
                self.point_after[j].push(dc);
            }
        }
    }

    /// Frames added (counted on the first angle).
    pub fn frames(&self) -> usize {
        self.angle_before.first().map_or(0, Vec::len)
    }

    /// Per actuated joint: median absolute angle error before and after, radians.
    pub fn angle_rows(&self) -> Vec<JointErrorRow> {
        rows(&self.angle_names, &self.angle_before, &self.angle_after)
    }

    /// Per estimated joint: median position error before and after, metres.
    pub fn point_rows(&self) -> Vec<JointErrorRow> {
        rows(&self.point_names, &self.point_before, &self.point_after)
    }

    /// Median position error before and after over all frames of the named joints together.
    pub fn pooled_points(&self, names: &[&str]) -> Option<(f64, f64)> {
        let mut b = Vec::new();
        let mut a = Vec::new();
        for (j, n) in self.point_names.iter().enumerate() {
            if names.contains(&n.as_str()) {
                b.extend(&self.point_before[j]);
                a.extend(&self.point_after[j]);
            }
        }
        Some((median(&mut b)?, median(&mut a)?))
    }

    /// Median angle error before and after over all frames of the named joints together.
    pub fn pooled_angles(&self, names: &[&str]) -> Option<(f64, f64)> {
        let mut b = Vec::new();
        let mut a = Vec::new();
        for (j, n) in self.angle_names.iter().enumerate() {
            if names.contains(&n.as_str()) {
                b.extend(&self.angle_before[j]);
                a.extend(&self.angle_after[j]);
            }
        }
        Some((median(&mut b)?, median(&mut a)?))
    }
}

fn rows(names: &[String], before: &[Vec<f64>], after: &[Vec<f64>]) -> Vec<JointErrorRow> {
    names
        .iter()
        .zip(before.iter().zip(after))
        .filter_map(|(n, (b, a))| {
            Some(JointErrorRow {
                name: n.clone(),
                before: median(&mut b.clone())?,
                after: median(&mut a.clone())?,
                frames: b.len(),
            })
        })
        .collect()
}

/// The difference of two angles, wrapped into [-pi, pi].
pub fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI {
        d - std::f64::consts::TAU
    } else {
        d
    }
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The median of finite values (sorts in place); `None` when empty.
pub fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians_before_and_after_per_joint_and_pooled() {
        let mut e = PoseErrors::new(vec!["a".into()], vec!["p".into(), "q".into()]);
        // Encoders off by 0.1 rad, corrected off by 0.01; positions off by 3 cm vs 1 cm.
        for k in 0..3 {
            let t = k as f64 * 0.2;
            e.add(
                &[t + 0.1],
                &[t - 0.01],
                &[t],
                &[[0.03, 0.0, 1.0], [0.0, 0.0, 1.0]],
                &[[0.01, 0.0, 1.0], [0.0, 0.0, 1.0]],
                &[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]],
            );
        }
        let a = &e.angle_rows()[0];
        assert!((a.before - 0.1).abs() < 1e-9 && (a.after - 0.01).abs() < 1e-9);
        assert_eq!(a.frames, 3);
        let (b, af) = e.pooled_points(&["p"]).unwrap();
        assert!((b - 0.03).abs() < 1e-9 && (af - 0.01).abs() < 1e-9);
        assert!(e.pooled_points(&["none"]).is_none());
        assert_eq!(e.frames(), 3);
    }

    #[test]
    fn angle_differences_wrap() {
        assert!((angle_diff(3.1, -3.1) - (6.2 - std::f64::consts::TAU)).abs() < 1e-12);
        assert!((angle_diff(0.2, 0.1) - 0.1).abs() < 1e-12);
    }
}
