//! The robot table hash: one stable digest that every stage compares to agree on the robot.

use sha2::{Digest, Sha256};

use crate::model::Robot;

/// The canonical text that the hash digests: joint names, types, axes, limits, mimics and origins
/// (the link lengths: a forest's votes depend on them) in URDF order, then the estimated joints and
/// the part table. Numbers are written with fixed precision so
/// that the text does not depend on float formatting.
pub fn canonical_table(robot: &Robot) -> String {
    let mut s = String::from("armpose-robot-table v1\n");
    for j in &robot.joints {
        let a = j.axis.into_inner();
        s.push_str(&format!(
            "joint {} {} axis {:.6} {:.6} {:.6} limits {:.6} {:.6}",
            j.name,
            j.kind.as_str(),
            a.x,
            a.y,
            a.z,
            j.limits.0,
            j.limits.1
        ));
        if let Some(m) = j.mimic {
            s.push_str(&format!(
                " mimic {} {:.6} {:.6}",
                robot.joints[m.target].name, m.multiplier, m.offset
            ));
        }
        let (t, r) = (
            j.origin.translation.vector,
            j.origin.rotation.to_rotation_matrix(),
        );
        let r = r.matrix();
        s.push_str(&format!(" origin {:.6} {:.6} {:.6}", t.x, t.y, t.z));
        for v in r.iter() {
            s.push_str(&format!(" {:.6}", v + 0.0));
        }
        s.push('\n');
    }
    let names = |ids: &[usize]| {
        ids.iter()
            .map(|&j| robot.joints[j].name.as_str())
            .collect::<Vec<_>>()
            .join(",")
    };
    s.push_str(&format!("estimated {}\n", names(&robot.parts.estimated)));
    for p in &robot.parts.parts {
        let links: Vec<&str> = p
            .links
            .iter()
            .map(|&l| robot.links[l].name.as_str())
            .collect();
        s.push_str(&format!(
            "part {} links {} votes {}\n",
            p.name,
            links.join(","),
            names(&p.votes_for)
        ));
    }
    s
}

/// SHA-256 of [`canonical_table`], as lowercase hex.
pub fn table_hash(robot: &Robot) -> String {
    let digest = Sha256::digest(canonical_table(robot).as_bytes());
    digest.iter().map(|b| format!("{b:02x}")).collect()
}
