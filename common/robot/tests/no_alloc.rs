//! The kinematic correction does not allocate in the steady state: after a few warm-up frames,
//! `Corrector::correct_into` and `joint_positions_in_camera_into` with kept buffers make no heap
//! allocation. Measured with a counting global allocator installed in this test binary.
//!
//! Only allocations made by the measuring thread are counted (a thread-local switch), so the test
//! harness's own threads cannot disturb the count.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};

use armpose_robot::{
    CorrectParams, Correction, Corrector, Forward, JointConfig, JointObservation, Robot,
    joint_positions_in_camera, joint_positions_in_camera_into,
};
use nalgebra::{Isometry3, Point3, Vector3};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// Whether this thread's allocations are counted (const-initialised, no destructor: safe to
    /// read from inside the allocator).
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

/// The system allocator, counting the allocations of threads that switched counting on.
struct CountingAlloc;

impl CountingAlloc {
    fn note(&self) {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
    }
}

// SAFETY: every call is forwarded to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        self.note();
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        self.note();
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        self.note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// Heap allocations made by this thread while `f` runs.
fn allocations_in(f: impl FnOnce()) -> u64 {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

/// A 4-joint arm with a finger and a pan/tilt head carrying an optical camera frame (the robot of
/// the corrector's unit tests).
const URDF: &str = include_str!("data/testbot.urdf");

const DESC_HEAD_CAMERA: &str = include_str!("data/testbot_head_camera.toml");

const DESC_FIXED_CAMERA: &str = include_str!("data/testbot_fixed_camera.toml");

/// A camera in the base frame, looking at the arm.
fn external_camera() -> Isometry3<f64> {
    armpose_robot::spatial::look_at(
        Point3::new(0.0, -0.4, 1.3),
        Point3::new(0.6, 0.0, 0.8),
        Vector3::z(),
    )
}

/// Inputs of one frame: an encoder reading and joint estimates.
struct Frame {
    theta0: JointConfig,
    estimates: Vec<Option<JointObservation>>,
}

/// `n` frames around `q`: the encoders biased by a few degrees, the estimates off by ~1 cm, some
/// missing, confidences varied.
fn frames(robot: &Robot, q: &JointConfig, camera: Option<&Isometry3<f64>>, n: usize) -> Vec<Frame> {
    (0..n)
        .map(|f| {
            let fk = f as f64;
            let q_true = JointConfig(
                q.0.iter()
                    .enumerate()
                    .map(|(i, v)| v + 0.02 * (0.7 * fk + i as f64).sin())
                    .collect(),
            );
            let theta0 = JointConfig(
                q_true
                    .0
                    .iter()
                    .enumerate()
                    .map(|(i, v)| v + (3.0 * (1.3 * fk + 2.0 * i as f64).cos()).to_radians())
                    .collect(),
            );
            let estimates = joint_positions_in_camera(robot, &q_true, camera)
                .unwrap()
                .into_iter()
                .enumerate()
                .map(|(e, mut position)| {
                    // Every seventh estimate (shifting with the frame) is missing.
                    if (e + f) % 7 == 3 {
                        return None;
                    }
                    for (k, p) in position.iter_mut().enumerate() {
                        *p += 0.01 * (((e * 3 + k) as f64) * 1.7 + fk).sin();
                    }
                    Some(JointObservation {
                        position,
                        confidence: 0.5 + 0.5 * ((e as f64) * 0.9 + fk).cos().abs(),
                    })
                })
                .collect();
            Frame { theta0, estimates }
        })
        .collect()
}

/// Warms a corrector up with 3 frames, then counts the allocations of 20 more (correction and
/// joint positions of the corrected pose, buffers kept), and checks the results against the
/// allocating calls.
fn check(what: &str, robot: &Robot, q: &JointConfig, camera: Option<&Isometry3<f64>>) {
    let inputs = frames(robot, q, camera, 23);
    let mut corrector = Corrector::new(robot, CorrectParams::default()).unwrap();
    let mut correction = Correction::default();
    let mut fk = Forward::default();
    let mut points = Vec::new();
    let mut run = |frame: &Frame, corrector: &mut Corrector| {
        corrector
            .correct_into(
                robot,
                &frame.theta0,
                &frame.estimates,
                camera,
                &mut correction,
            )
            .unwrap();
        joint_positions_in_camera_into(robot, &correction.config, camera, &mut fk, &mut points)
            .unwrap();
        assert_eq!(points.len(), robot.parts.estimated.len());
        (correction.clone(), points.clone())
    };
    let mut results = Vec::with_capacity(inputs.len());
    for frame in &inputs[..3] {
        results.push(run(frame, &mut corrector));
    }
    let mut in_window = Vec::with_capacity(20);
    let mut iterations = 0;
    let n = allocations_in(|| {
        for frame in &inputs[3..] {
            corrector
                .correct_into(
                    robot,
                    &frame.theta0,
                    &frame.estimates,
                    camera,
                    &mut correction,
                )
                .unwrap();
            joint_positions_in_camera_into(robot, &correction.config, camera, &mut fk, &mut points)
                .unwrap();
            iterations += correction.iterations;
            // Copied into preallocated storage (no allocation): the corrected pose's first point
            // and residual, to compare below.
            in_window.push((correction.residual_m, correction.iterations, points[0]));
        }
    });
    assert_eq!(n, 0, "{what}: {n} allocations in 20 corrections");
    assert!(
        iterations > 20,
        "{what}: only {iterations} iterations: the corrections did little"
    );
    // The buffer-reusing calls give what the allocating ones give, to the last bit.
    let mut fresh = Corrector::new(robot, CorrectParams::default()).unwrap();
    for (f, frame) in inputs.iter().enumerate() {
        let c = fresh
            .correct(robot, &frame.theta0, &frame.estimates, camera)
            .unwrap();
        let p = joint_positions_in_camera(robot, &c.config, camera).unwrap();
        if f < 3 {
            assert_eq!(
                (&c, &p),
                (&results[f].0, &results[f].1),
                "{what}: frame {f}"
            );
        } else {
            let (residual, iterations, p0) = in_window[f - 3];
            assert_eq!(
                (c.residual_m, c.iterations, p[0]),
                (residual, iterations, p0),
                "{what}: frame {f}"
            );
        }
    }
}

fn config(robot: &Robot, values: &[(&str, f64)]) -> JointConfig {
    let named: BTreeMap<String, f64> = values.iter().map(|(n, v)| (n.to_string(), *v)).collect();
    JointConfig::from_named(robot, &JointConfig::zeros(robot), &named).unwrap()
}

/// One test only: the count is per thread, but one test keeps the binary's story simple.
#[test]
fn corrections_do_not_allocate_after_warm_up() {
    // The counter counts (the zero below is not vacuous).
    let counted = allocations_in(|| drop(std::hint::black_box(vec![1u8; 100])));
    assert_eq!(counted, 1);

    let head = Robot::from_text("test/testbot", URDF, Some(DESC_HEAD_CAMERA)).unwrap();
    let q = config(
        &head,
        &[
            ("head_pan", 0.1),
            ("head_tilt", 0.7),
            ("j1", 0.3),
            ("j2", 0.6),
            ("j3", 0.8),
            ("j4", 0.4),
            ("finger", 0.2),
        ],
    );
    check("camera on the head", &head, &q, None);

    let fixed = Robot::from_text("test/testbot", URDF, Some(DESC_FIXED_CAMERA)).unwrap();
    check("fixed camera", &fixed, &q, Some(&external_camera()));

    // The default robot (30 estimated joints, 24 actuated): the sizes of the real pipeline.
    let robot = common::dual_wam();
    let mut named: BTreeMap<String, f64> = robot
        .synth_hints
        .motion_ranges_deg
        .iter()
        .map(|(n, [lo, hi])| (n.clone(), (0.3 * lo + 0.7 * hi).to_radians()))
        .collect();
    if let Some(pose) = robot.synth_hints.camera_poses.first() {
        for (n, v) in pose {
            named.insert(n.clone(), v.to_radians());
        }
    }
    let q = JointConfig::from_named(&robot, &JointConfig::mid_range(&robot), &named).unwrap();
    check("default robot", &robot, &q, None);
}
