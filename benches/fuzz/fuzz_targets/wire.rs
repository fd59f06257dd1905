//! The messages a stage reads, from any bytes laid over their wire layout (every field is a
//! plain number, so any bytes are a value a publisher could send): the checks and the
//! computations a stage runs on them return an answer or an error, never panic.
#![no_main]

use std::sync::OnceLock;

use armpose_messages::{DepthHeader, EncoderReading, JointEstimates};
use armpose_robot::{CorrectParams, Corrector, JointConfig, Robot};
use libfuzzer_sys::fuzz_target;

/// `T` from the front of `bytes`, if there are enough.
fn read<T: Copy>(bytes: &[u8]) -> Option<T> {
    (bytes.len() >= size_of::<T>())
        // SAFETY: T is one of the wire's #[repr(C)] structs of plain numbers (no bool, enum or
        // reference), for which every bit pattern is a value.
        .then(|| unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

fn robot() -> &'static Robot {
    static ROBOT: OnceLock<Robot> = OnceLock::new();
    ROBOT.get_or_init(|| armpose_models::default_robot().expect("the default robot"))
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    match which % 3 {
        // Classify and kinematics: the depth frame's header against its number of values.
        0 => {
            if let (Some(h), Some(len)) = (read::<DepthHeader>(rest), rest.get(..4)) {
                let values = u32::from_le_bytes(len.try_into().unwrap()) as usize;
                if armpose_stage::checks::check_depth(&h, values).is_ok() {
                    let _ = armpose_stage::frames::camera_of(&h);
                }
            }
        }
        // Kinematics: the joint estimates and an encoder reading into the correction.
        1 => {
            let Some(est) = read::<JointEstimates>(rest) else {
                return;
            };
            let robot = robot();
            let mut obs = vec![None; robot.parts.estimated.len()];
            armpose_stage::frames::joint_observations(&est, &mut obs);
            let reading = rest
                .get(size_of::<JointEstimates>()..)
                .and_then(read::<EncoderReading>);
            let theta0 = match reading {
                Some(r) => {
                    let n = robot.actuated.len().min(r.angles.len());
                    JointConfig(r.angles[..n].to_vec())
                }
                None => JointConfig::zeros(robot),
            };
            if let Ok(mut c) = Corrector::new(robot, CorrectParams::default()) {
                let _ = c.correct(robot, &theta0, &obs, None);
            }
        }
        // Any status a pose may carry.
        _ => {
            if let Some(v) = read::<u32>(rest) {
                let _ = armpose_messages::PoseStatus::from_u32(v).map(|s| s.as_str());
            }
        }
    }
});
