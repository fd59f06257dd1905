//! Counter-based random numbers: the same (seed, frame, pixel) always gives the same value,
//! whatever the thread that asks, so that rendered noise is reproducible.

/// A well-mixed 64-bit hash of three words (SplitMix64 finaliser over a combination).
#[inline]
pub fn hash3(seed: u64, a: u64, b: u64) -> u64 {
    let mut z =
        seed ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform number in (0, 1) from a hash.
#[inline]
pub fn unit(h: u64) -> f64 {
    ((h >> 11) as f64 + 0.5) * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal number for (seed, a, b), by Box-Muller.
#[inline]
pub fn gaussian(seed: u64, a: u64, b: u64) -> f64 {
    let u1 = unit(hash3(seed, a, b));
    let u2 = unit(hash3(seed ^ 0x5851_F42D_4C95_7F2D, a, b));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
