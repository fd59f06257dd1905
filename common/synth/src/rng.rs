//! Seeded generators for each purpose and index, so that frames are independent of each other.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a random stream is for; each gets its own stream per index.
#[derive(Clone, Copy)]
pub(crate) enum Stream {
    Trajectory = 1,
    Perturbation = 2,
    Layout = 3,
    Camera = 4,
    CameraJitter = 5,
    EncoderBias = 6,
    EncoderNoise = 7,
    Sensor = 8,
    Occluders = 9,
    CameraPoseError = 10,
}

/// The generator for (seed, stream, index).
pub(crate) fn rng(seed: u64, stream: Stream, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(armpose_render::noise::hash3(seed, stream as u64, index))
}

/// A per-frame seed for the sensor's counter-based noise.
pub(crate) fn sensor_seed(seed: u64) -> u64 {
    armpose_render::noise::hash3(seed, Stream::Sensor as u64, 0)
}
