//! Rendering benchmarks: the Panda (ideal sensor) and the default robot in the room with the
//! structured-light model, at 1 and 2 threads. Run: cargo bench -p armpose-benches --bench render

use armpose_synth::{Generator, SynthConfig};
use criterion::{Criterion, criterion_group, criterion_main};

fn with_threads<R: Send>(n: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .expect("pool")
        .install(f)
}

fn bench_render(c: &mut Criterion) {
    let panda = armpose_benches::panda_frame();
    let mut g = c.benchmark_group("render");
    g.sample_size(30);
    for threads in [1, 2] {
        g.bench_function(format!("panda_ideal_640x480_{threads}t"), |b| {
            with_threads(threads, || {
                b.iter(|| {
                    panda
                        .camera
                        .capture(&panda.scene, &panda.poses, &panda.camera_pose, 1, 0)
                })
            })
        });
    }
    let robot = armpose_models::default_robot().expect("default robot");
    let cfg = SynthConfig::defaults_for(&robot);
    let generator = Generator::new(&robot, cfg).expect("generator");
    for threads in [1, 2] {
        let mut i = 0u64;
        g.bench_function(format!("dual_wam_room_kinect_640x480_{threads}t"), |b| {
            with_threads(threads, || {
                b.iter(|| {
                    i += 1;
                    generator.frame(i).expect("frame")
                })
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_render);
criterion_main!(benches);
