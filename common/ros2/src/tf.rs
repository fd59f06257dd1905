//! A transform tree from `/tf` and `/tf_static`: where one frame is in another at a time.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::msg::{TfMessage, Transform};

/// A frame's parent and its poses in the parent: (stamp ns, parent_T_child) in time order, a
/// static one at time 0.
type Link = (String, Vec<(u64, Isometry3<f64>)>);

/// The transforms of a recording, by child frame: each one's parent and its poses in time.
#[derive(Debug, Default, Clone)]
pub struct TfBuffer {
    frames: BTreeMap<String, Link>,
}

/// The isometry of a ROS transform (its quaternion normalised).
pub fn isometry(t: &Transform) -> Isometry3<f64> {
    let (p, q) = (t.translation, t.rotation);
    Isometry3::from_parts(
        Translation3::new(p.x, p.y, p.z),
        UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

impl TfBuffer {
    /// Adds a message's transforms (`static_`: from `/tf_static`, valid at every time).
    /// Transforms whose numbers are not finite are left out.
    pub fn add(&mut self, msg: &TfMessage, static_: bool) {
        for t in &msg.transforms {
            let iso = isometry(&t.transform);
            if !iso.translation.vector.iter().all(|v| v.is_finite())
                || !iso.rotation.coords.iter().all(|v| v.is_finite())
            {
                continue;
            }
            let stamp = if static_ { 0 } else { t.header.stamp.to_ns() };
            let entry = self
                .frames
                .entry(t.child_frame_id.clone())
                .or_insert_with(|| (t.header.frame_id.clone(), Vec::new()));
            entry.0 = t.header.frame_id.clone();
            let at = entry.1.partition_point(|(s, _)| *s <= stamp);
            entry.1.insert(at, (stamp, iso));
        }
    }

    /// The frames the buffer knows (children and parents).
    pub fn frame_names(&self) -> Vec<String> {
        let mut names: Vec<String> = self
            .frames
            .iter()
            .flat_map(|(c, (p, _))| [c.clone(), p.clone()])
            .collect();
        names.sort();
        names.dedup();
        names
    }

    /// `parent_T_child` of `child` at `stamp`: the latest at or before it, else the first.
    fn step(&self, child: &str, stamp: u64) -> Option<(&str, Isometry3<f64>)> {
        let (parent, poses) = self.frames.get(child)?;
        let i = poses.partition_point(|(s, _)| *s <= stamp);
        let (_, iso) = poses[i.saturating_sub(1)];
        Some((parent.as_str(), iso))
    }

    /// `root_T_frame` for each ancestor `root` of `frame`, itself first (identity).
    fn chain(&self, frame: &str, stamp: u64) -> Vec<(String, Isometry3<f64>)> {
        let mut out = vec![(frame.to_string(), Isometry3::identity())];
        let mut acc = Isometry3::identity();
        let mut at = frame.to_string();
        while let Some((parent, iso)) = self.step(&at, stamp) {
            if out.iter().any(|(n, _)| n == parent) || out.len() > 1024 {
                break; // a loop in the tree
            }
            acc = iso * acc;
            at = parent.to_string();
            out.push((at.clone(), acc));
        }
        out
    }

    /// `target_T_source` at `stamp`: where `source` is in `target`, through their nearest common
    /// ancestor; `None` when they are not in one tree.
    pub fn lookup(&self, target: &str, source: &str, stamp: u64) -> Option<Isometry3<f64>> {
        let up_source = self.chain(source, stamp);
        let up_target = self.chain(target, stamp);
        up_source.iter().find_map(|(anc, anc_t_source)| {
            up_target
                .iter()
                .find(|(n, _)| n == anc)
                .map(|(_, anc_t_target)| anc_t_target.inverse() * anc_t_source)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{Header, Time, TransformStamped, Vector3};

    fn tf(parent: &str, child: &str, sec: i32, x: f64) -> TransformStamped {
        TransformStamped {
            header: Header {
                stamp: Time { sec, nanosec: 0 },
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            transform: Transform {
                translation: Vector3 { x, y: 0.0, z: 0.0 },
                ..Default::default()
            },
        }
    }

    #[test]
    fn a_lookup_goes_through_the_common_ancestor_at_the_stamp() {
        let mut b = TfBuffer::default();
        b.add(
            &TfMessage {
                transforms: vec![tf("world", "base", 0, 1.0)],
            },
            true,
        );
        b.add(
            &TfMessage {
                transforms: vec![
                    tf("world", "camera", 10, 3.0),
                    tf("world", "camera", 20, 5.0),
                ],
            },
            false,
        );
        let at = |s: i32| {
            b.lookup("base", "camera", s as u64 * 1_000_000_000)
                .unwrap()
        };
        assert_eq!(at(15).translation.vector.x, 2.0);
        assert_eq!(at(25).translation.vector.x, 4.0);
        assert_eq!(
            at(5).translation.vector.x,
            2.0,
            "before the first: the first"
        );
        assert!(b.lookup("base", "nowhere", 0).is_none());
        assert_eq!(b.frame_names(), vec!["base", "camera", "world"]);
    }
}
