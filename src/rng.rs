//! A small deterministic RNG (SplitMix64): the same seed gives the same drive on
//! every machine and thread count, which the tests rely on (same seed, same bytes).

/// SplitMix64 generator.
#[derive(Debug, Clone)]
pub struct Rng(u64);

/// Mix a value into a well-distributed 64-bit hash (SplitMix64's finaliser).
pub fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A stable, well-spread colour for an id that has no class colour (clusters,
/// segments, instances): the same id gets the same colour in every view.
pub fn id_colour(id: u32) -> [u8; 3] {
    let h = mix(id as u64 + 1);
    [
        64 + (h & 0xbf) as u8,
        64 + (h >> 8 & 0xbf) as u8,
        64 + (h >> 16 & 0xbf) as u8,
    ]
}

/// A uniform value in [0, 1) from a hash.
pub fn unit(hash: u64) -> f32 {
    (hash >> 40) as f32 / (1u64 << 24) as f32
}

impl Rng {
    /// A generator for `seed` and a stream id (so unrelated draws do not share a sequence).
    pub fn new(seed: u64, stream: u64) -> Self {
        Self(mix(seed ^ mix(stream.wrapping_add(0x9E37_79B9_7F4A_7C15))))
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.0)
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f32 {
        unit(self.next_u64())
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f32) -> bool {
        self.unit() < p
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = self.unit().max(1e-7);
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }

    /// Uniform integer in [0, n).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * n as f64) as usize
    }
}
