//! The embedded defaults agree with each other: the shipped forest was trained for the default robot.

#[test]
fn the_shipped_forest_belongs_to_the_default_robot() {
    let robot = armpose_models::default_robot().expect("the default robot loads");
    let forest = armpose_models::default_forest().expect("the shipped forest decodes");
    let h = &forest.header;
    assert_eq!(h.robot_name, robot.name);
    assert_eq!(
        h.robot_hash,
        robot.table_hash(),
        "the default robot's table changed: retrain the shipped forest (models/README.md)"
    );
    let mut classes = vec!["background".to_string()];
    classes.extend(robot.parts.parts.iter().map(|p| p.name.clone()));
    assert_eq!(h.classes.class_names, classes);
    let joints: Vec<String> = robot
        .parts
        .estimated
        .iter()
        .map(|&j| robot.joints[j].name.clone())
        .collect();
    assert_eq!(h.classes.joint_names, joints);
    assert_eq!(forest.trees.len(), 5);
    assert!(h.with_background);
    assert!(
        armpose_models::DEFAULT_FOREST_BYTES.len() <= 25_000_000,
        "the shipped forest must stay within 25 MB"
    );
    // d_max is not nearer than the sensor's far range (3 m).
    assert!(h.features.d_max_mm >= 3000);
    // It was trained for the paper's camera, which the default synthetic source images with.
    assert_eq!(
        h.camera,
        Some(armpose_robot::intrinsics::Intrinsics::xtion())
    );
}

#[test]
fn the_compiled_in_forest_passes_every_check_of_a_forest_file() {
    // `default_forest` leaves out the trees' checksum (the bytes are the executable's own): the
    // file that is compiled in must pass it, and decode to the same forest.
    let path = std::path::Path::new(armpose_models::DEFAULT_FOREST_SOURCE);
    let checked = armpose_forest::model_file::decode(armpose_models::DEFAULT_FOREST_BYTES, path)
        .expect("the shipped forest's checksum matches its trees");
    let embedded = armpose_models::default_forest().unwrap();
    assert!(checked.trees == embedded.trees && checked.header == embedded.header);
}
