//! With `ARMPOSE_ALLOW_OUTSIDE_MESHES=1`, a mesh path may lead out of the robot's folders (a
//! test binary of its own: the variable is the process's).

use armpose_robot::{ALLOW_OUTSIDE_MESHES_ENV, Robot};

#[test]
fn the_variable_lets_a_mesh_path_lead_out_of_the_robots_folders() {
    let dir = tempfile::tempdir().unwrap();
    let urdf_dir = dir.path().join("robot/urdf");
    std::fs::create_dir_all(&urdf_dir).unwrap();
    let stl = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.1 0 0\nvertex 0 0.1 0\nendloop\nendfacet\nendsolid t\n";
    std::fs::write(dir.path().join("outside.stl"), stl).unwrap();
    let path = urdf_dir.join("r.urdf");
    std::fs::write(
        &path,
        r#"<robot name="t"><link name="base"><visual><geometry><mesh filename="../../outside.stl"/></geometry></visual></link></robot>"#,
    )
    .unwrap();
    assert!(Robot::load(&path).is_err(), "loaded without the variable");
    // SAFETY: this binary's only test; no other thread reads the environment now.
    unsafe { std::env::set_var(ALLOW_OUTSIDE_MESHES_ENV, "1") };
    let robot = Robot::load(&path).unwrap();
    assert_eq!(robot.links.len(), 1);
}
