//! Times our renderer on the Panda comparison frame and prints JSON (used by render_vs_pybullet.py).
//! Usage: render-panda [FRAMES]   (one thread, as pybullet's renderer)

use std::time::Instant;

fn main() {
    let frames: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(50);
    let f = armpose_benches::panda_frame();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("thread pool");
    let mut times = Vec::with_capacity(frames);
    let mut robot_pixels = 0;
    pool.install(|| {
        for i in 0..frames + 3 {
            let t = Instant::now();
            // Kinematics, body poses and the rendering: all the per-frame work.
            let poses = f
                .scene
                .world_poses(&f.robot.forward(&f.q).expect("forward kinematics"));
            let img = f
                .camera
                .capture(&f.scene, &poses, &f.camera_pose, 1, i as u64);
            let dt = t.elapsed().as_secs_f64() * 1e3;
            robot_pixels = img.depth.iter().filter(|&&z| z > 0.0).count();
            if i >= 3 {
                times.push(dt);
            }
        }
    });
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    println!(
        "{}",
        serde_json::json!({
            "renderer": "armpose rasteriser (ideal sensor, depth + labels)",
            "threads": 1,
            "frames": frames,
            "median_ms": median,
            "min_ms": times[0],
            "robot_pixels": robot_pixels,
            "triangles": f.scene.triangles(),
        })
    );
}
