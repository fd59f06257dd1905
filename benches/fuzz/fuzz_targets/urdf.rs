//! The robot loader on any URDF text and `armpose.toml` description (split at the first NUL
//! byte): it returns a robot or a typed error, never panics, overflows or aborts.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let (urdf, description) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], Some(&data[i + 1..])),
        None => (data, None),
    };
    let Ok(urdf) = std::str::from_utf8(urdf) else {
        return;
    };
    let description = description.and_then(|d| std::str::from_utf8(d).ok());
    if let Ok(robot) = armpose_robot::Robot::from_text("fuzz", urdf, description) {
        // What every user of a loaded robot does first.
        let q = armpose_robot::JointConfig::zeros(&robot);
        let _ = robot.forward(&q);
    }
});
