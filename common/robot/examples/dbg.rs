use armpose_robot::*;
fn main() {
    let r = Robot::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/dual_wam")).unwrap();
    let f = r.forward(&JointConfig::zeros(&r)).unwrap();
    for n in ["torso", "head_pan_link", "head_tilt_link", "camera_link", "camera_optical"] {
        let l = r.link(n).unwrap();
        println!("{n}: {:?} parent_joint {:?}", f.links[l].translation.vector.as_slice(), r.links[l].parent_joint.map(|j| (&r.joints[j].name, r.joints[j].origin.translation.vector.as_slice().to_vec(), r.links[r.joints[j].parent].name.clone())));
    }
}
