//! Joint-angle and joint-position errors of a corrected pose against the truth, beside the errors
//! of the raw encoders (beyond the paper: how much the kinematic correction helps).

use crate::stats::median;
use serde::Serialize;

/// Per-frame errors collected per joint and per method (the raw encoders, and each way of
/// correcting them), against the truth.
#[derive(Debug, Clone)]
pub struct PoseErrors {
    methods: Vec<String>,
    angle_names: Vec<String>,
    point_names: Vec<String>,
    /// Per method, per actuated joint, the absolute angle errors of the frames.
    angles: Vec<Vec<Vec<f64>>>,
    /// Per method, per estimated joint, the position errors of the frames.
    points: Vec<Vec<Vec<f64>>>,
}

/// One joint's median errors over the frames, before and after a correction.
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
    /// Errors of two methods, `encoders` and `corrected`, for the joints with these angle names
    /// (actuated joints) and point names (estimated joints).
    pub fn new(angle_names: Vec<String>, point_names: Vec<String>) -> Self {
        Self::with_methods(&["encoders", "corrected"], angle_names, point_names)
    }

    /// Errors of the named methods.
    pub fn with_methods(
        methods: &[&str],
        angle_names: Vec<String>,
        point_names: Vec<String>,
    ) -> Self {
        let (na, np) = (angle_names.len(), point_names.len());
        PoseErrors {
            methods: methods.iter().map(|m| m.to_string()).collect(),
            angle_names,
            point_names,
            angles: vec![vec![Vec::new(); na]; methods.len()],
            points: vec![vec![Vec::new(); np]; methods.len()],
        }
    }

    /// The methods, in the order they were given.
    pub fn methods(&self) -> &[String] {
        &self.methods
    }

    /// Adds a frame of the first two methods: encoder, corrected and true angles; encoder-pose,
    /// corrected-pose and true joint positions (same frame, metres). Non-finite values are not
    /// counted.
    pub fn add(
        &mut self,
        encoders: &[f64],
        corrected: &[f64],
        truth: &[f64],
        encoder_points: &[[f64; 3]],
        corrected_points: &[[f64; 3]],
        true_points: &[[f64; 3]],
    ) {
        self.add_method(0, encoders, truth, encoder_points, true_points);
        self.add_method(1, corrected, truth, corrected_points, true_points);
    }

    /// Adds one method's frame: its angles against the true ones, its joint positions against the
    /// true ones. Non-finite values are not counted.
    pub fn add_method(
        &mut self,
        method: usize,
        angles: &[f64],
        truth: &[f64],
        points: &[[f64; 3]],
        true_points: &[[f64; 3]],
    ) {
        for j in 0..self.angle_names.len() {
            let (Some(&a), Some(&t)) = (angles.get(j), truth.get(j)) else {
                continue;
            };
            if a.is_finite() && t.is_finite() {
                self.angles[method][j].push(angle_diff(a, t).abs());
            }
        }
        for j in 0..self.point_names.len() {
            let (Some(p), Some(t)) = (points.get(j), true_points.get(j)) else {
                continue;
            };
            let d = dist(p, t);
            if d.is_finite() {
                self.points[method][j].push(d);
            }
        }
    }

    /// Frames added (counted on the first method's first angle).
    pub fn frames(&self) -> usize {
        self.angles
            .first()
            .and_then(|m| m.first())
            .map_or(0, Vec::len)
    }

    /// Per actuated joint: median absolute angle error of the first two methods, radians.
    pub fn angle_rows(&self) -> Vec<JointErrorRow> {
        rows(&self.angle_names, &self.angles[0], &self.angles[1])
    }

    /// Per estimated joint: median position error of the first two methods, metres.
    pub fn point_rows(&self) -> Vec<JointErrorRow> {
        rows(&self.point_names, &self.points[0], &self.points[1])
    }

    /// Per actuated joint, the median angle error of each method (radians; `None` without
    /// frames) and the frames of the first.
    pub fn angle_table(&self) -> Vec<(String, Vec<Option<f64>>, usize)> {
        table(&self.angle_names, &self.angles)
    }

    /// Per estimated joint, the same for positions (metres).
    pub fn point_table(&self) -> Vec<(String, Vec<Option<f64>>, usize)> {
        table(&self.point_names, &self.points)
    }

    /// Median position error of the first two methods over all frames of the named joints.
    pub fn pooled_points(&self, names: &[&str]) -> Option<(f64, f64)> {
        Some((
            self.pooled_points_of(0, names)?,
            self.pooled_points_of(1, names)?,
        ))
    }

    /// Median angle error of the first two methods over all frames of the named joints.
    pub fn pooled_angles(&self, names: &[&str]) -> Option<(f64, f64)> {
        Some((
            self.pooled_angles_of(0, names)?,
            self.pooled_angles_of(1, names)?,
        ))
    }

    /// Median position error of one method over all frames of the named joints together.
    pub fn pooled_points_of(&self, method: usize, names: &[&str]) -> Option<f64> {
        pooled(&self.point_names, &self.points[method], names)
    }

    /// Median angle error of one method over all frames of the named joints together.
    pub fn pooled_angles_of(&self, method: usize, names: &[&str]) -> Option<f64> {
        pooled(&self.angle_names, &self.angles[method], names)
    }
}

fn pooled(all: &[String], per_joint: &[Vec<f64>], names: &[&str]) -> Option<f64> {
    let mut v: Vec<f64> = all
        .iter()
        .zip(per_joint)
        .filter(|(n, _)| names.contains(&n.as_str()))
        .flat_map(|(_, e)| e.iter().copied())
        .collect();
    median(&mut v)
}

fn table(names: &[String], per_method: &[Vec<Vec<f64>>]) -> Vec<(String, Vec<Option<f64>>, usize)> {
    names
        .iter()
        .enumerate()
        .map(|(j, n)| {
            let medians = per_method
                .iter()
                .map(|m| median(&mut m[j].clone()))
                .collect();
            (
                n.clone(),
                medians,
                per_method.first().map_or(0, |m| m[j].len()),
            )
        })
        .collect()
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

#[cfg(test)]
mod method_tests {
    use super::*;

    #[test]
    fn each_method_keeps_its_own_errors() {
        let mut e = PoseErrors::with_methods(
            &["encoders", "votes", "dense"],
            vec!["a".into(), "b".into()],
            vec!["p".into()],
        );
        for k in 0..5 {
            let t = [0.1 * k as f64, -0.2];
            let tp = [[0.0, 0.0, 1.0]];
            e.add_method(0, &[t[0] + 0.04, t[1] - 0.04], &t, &[[0.04, 0.0, 1.0]], &tp);
            e.add_method(1, &[t[0] + 0.02, t[1]], &t, &[[0.0, 0.02, 1.0]], &tp);
            e.add_method(2, &[t[0] - 0.01, t[1] + 0.01], &t, &[[0.0, 0.0, 1.01]], &tp);
        }
        assert_eq!(e.frames(), 5);
        assert_eq!(e.methods(), ["encoders", "votes", "dense"]);
        let close = |a: Option<f64>, b: f64| (a.unwrap() - b).abs() < 1e-9;
        assert!(close(e.pooled_angles_of(0, &["a", "b"]), 0.04));
        // votes: 0.02 on a, 0 on b -> median of five 0.02 and five 0 is 0.01.
        assert!(close(e.pooled_angles_of(1, &["a", "b"]), 0.01));
        assert!(close(e.pooled_angles_of(2, &["a"]), 0.01));
        assert!(close(e.pooled_points_of(1, &["p"]), 0.02));
        let table = e.angle_table();
        assert_eq!(table[1].0, "b");
        assert!(close(table[1].1[1], 0.0) && close(table[1].1[2], 0.01));
        assert_eq!(table[1].2, 5);
        assert!(e.pooled_angles_of(0, &["none"]).is_none());
    }
}
