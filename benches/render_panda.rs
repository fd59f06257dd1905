//! Times our renderer on the Panda comparison frame and prints JSON (used by render_vs_pybullet.py).
//! Usage: render-panda [FRAMES]   (one thread, as pybullet's renderer)
//!        render-panda depth REQUESTS.json OUT.npy
//!
//! The `depth` mode renders the Panda's ideal depth for every request of REQUESTS.json (a JSON
//! list of `{"joints": {name: value}, "camera_pose": 4 x 4 rows}`, see
//! `armpose_benches::DepthRequest`) with the 640 x 480, f = 580 px, principal point (320, 240)
//! camera, writes them to OUT.npy as float32 metres, shape (frames, 480, 640), z along the optical
//! axis, 0 where nothing was hit, and prints the intrinsics and timings as JSON.

use std::path::Path;
use std::time::Instant;

use armpose_benches::{DepthRequest, panda_urdf, render_ideal_depth, write_npy_f32};
use armpose_render::{DepthCamera, Intrinsics, RenderScene, SensorModel};
use armpose_robot::Robot;

fn depth_mode(requests: &Path, out: &Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(requests)?;
    let reqs: Vec<DepthRequest> = serde_json::from_str(&text)?;
    let robot = Robot::load(panda_urdf())?;
    let scene = RenderScene::robot(&robot);
    let intr = Intrinsics::xtion();
    let camera = DepthCamera::new(intr, SensorModel::ideal());
    let (w, h) = (intr.width as usize, intr.height as usize);
    let mut depth = Vec::with_capacity(reqs.len() * w * h);
    let t = Instant::now();
    for r in &reqs {
        depth.extend_from_slice(&render_ideal_depth(&robot, &scene, &camera, r)?.depth);
    }
    let ms = t.elapsed().as_secs_f64() * 1e3;
    write_npy_f32(out, &[reqs.len(), h, w], &depth)?;
    println!(
        "{}",
        serde_json::json!({
            "frames": reqs.len(),
            "width": intr.width, "height": intr.height,
            "fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
            "near_m": armpose_render::Rasterizer::new(intr).near,
            "triangles": scene.triangles(),
            "total_ms": ms,
            "out": out.display().to_string(),
        })
    );
    Ok(())
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("depth") {
        let (Some(req), Some(out)) = (args.get(2), args.get(3)) else {
            eprintln!("usage: render-panda depth REQUESTS.json OUT.npy");
            std::process::exit(2);
        };
        if let Err(e) = depth_mode(Path::new(req), Path::new(out)) {
            eprintln!("render-panda depth: {e:#}");
            std::process::exit(1);
        }
        return;
    }
    let frames: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(50);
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
    let median = armpose_metrics::stats::median(&mut times).unwrap_or(f64::NAN);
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
