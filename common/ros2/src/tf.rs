//! A transform tree from `/tf` and `/tf_static`: where one frame is in another at a time.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::msg::{TfMessage, Transform};

/// A frame's parent and its poses in the parent.
#[derive(Debug, Clone)]
struct Link {
    parent: String,
    /// (stamp ns, parent_T_child) in time order, a static one at time 0.
    poses: Vec<(u64, Isometry3<f64>)>,
    /// Whether `/tf` (not only `/tf_static`) has given this frame's pose.
    moving: bool,
}

/// A frame above another in the tree (see [`TfBuffer::ancestors`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Ancestor {
    /// Its name.
    pub frame: String,
    /// `ancestor_T_frame`: where the frame asked about is in it.
    pub pose: Isometry3<f64>,
    /// Whether every hop from the frame up to it came from `/tf_static` only (fixed in time).
    pub fixed: bool,
}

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
                .or_insert_with(|| Link {
                    parent: t.header.frame_id.clone(),
                    poses: Vec::new(),
                    moving: false,
                });
            entry.parent = t.header.frame_id.clone();
            entry.moving |= !static_;
            let at = entry.poses.partition_point(|(s, _)| *s <= stamp);
            entry.poses.insert(at, (stamp, iso));
        }
    }

    /// Forgets the poses older than `stamp` that no lookup at or after it needs: each frame keeps
    /// its latest pose before `stamp` and all after (a bound on memory for a live source).
    pub fn prune_before(&mut self, stamp: u64) {
        for link in self.frames.values_mut() {
            let older = link.poses.partition_point(|(s, _)| *s < stamp);
            link.poses.drain(..older.saturating_sub(1));
        }
    }

    /// The poses the buffer holds, over all frames.
    pub fn len(&self) -> usize {
        self.frames.values().map(|l| l.poses.len()).sum()
    }

    /// Whether the buffer holds no transform.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// The frames the buffer knows (children and parents).
    pub fn frame_names(&self) -> Vec<String> {
        let mut names: Vec<String> = self
            .frames
            .iter()
            .flat_map(|(c, l)| [c.clone(), l.parent.clone()])
            .collect();
        names.sort();
        names.dedup();
        names
    }

    /// `parent_T_child` of `child` at `stamp` (the latest at or before it, else the first) and
    /// whether it is fixed (from `/tf_static` only).
    fn step(&self, child: &str, stamp: u64) -> Option<(&str, Isometry3<f64>, bool)> {
        let link = self.frames.get(child)?;
        let i = link.poses.partition_point(|(s, _)| *s <= stamp);
        let (_, iso) = *link.poses.get(i.saturating_sub(1))?;
        Some((link.parent.as_str(), iso, !link.moving))
    }

    /// `root_T_frame` for each ancestor `root` of `frame`, itself first (identity).
    fn chain(&self, frame: &str, stamp: u64) -> Vec<(String, Isometry3<f64>)> {
        let mut out = vec![(frame.to_string(), Isometry3::identity())];
        out.extend(
            self.ancestors(frame, stamp)
                .into_iter()
                .map(|a| (a.frame, a.pose)),
        );
        out
    }

    /// The frames above `frame` (its parent, the parent's parent, ...), nearest first, each with
    /// `ancestor_T_frame` at `stamp`; empty for a frame the buffer does not place.
    pub fn ancestors(&self, frame: &str, stamp: u64) -> Vec<Ancestor> {
        let mut out: Vec<Ancestor> = Vec::new();
        let (mut pose, mut fixed) = (Isometry3::identity(), true);
        let mut at = frame.to_string();
        while let Some((parent, iso, static_)) = self.step(&at, stamp) {
            if parent == frame || out.iter().any(|a| a.frame == parent) || out.len() > 1024 {
                break; // a loop in the tree
            }
            pose = iso * pose;
            fixed &= static_;
            at = parent.to_string();
            out.push(Ancestor {
                frame: at.clone(),
                pose,
                fixed,
            });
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
        // Above the camera: the world, through a hop that /tf gives (not fixed).
        let up = b.ancestors("camera", 15 * 1_000_000_000);
        assert_eq!(up.len(), 1);
        assert_eq!((up[0].frame.as_str(), up[0].fixed), ("world", false));
        assert!(b.ancestors("base", 0)[0].fixed);
        assert!(b.ancestors("world", 0).is_empty());
        // Pruning keeps the latest pose before the time: lookups from then on are unchanged.
        assert_eq!(b.len(), 3);
        b.prune_before(25 * 1_000_000_000);
        assert_eq!(b.len(), 2, "the static pose and the camera's latest");
        let x = b.lookup("base", "camera", 25 * 1_000_000_000).unwrap();
        assert_eq!(x.translation.vector.x, 4.0);
    }
}
