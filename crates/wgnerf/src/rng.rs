//! Counter-based random numbers shared bit for bit with `shaders/random.wgsl` (ray draws,
//! jitter, backgrounds, the occupancy grid's choices): every random choice of a training step is a hash of (seed, step,
//! ray, sample), so a resumed run draws exactly what an uninterrupted one would, and the CPU
//! reference draws what the GPU draws.

/// PCG-RXS-M-XS hash of one 32-bit word (Jarzynski & Olano, "Hash Functions for GPU Rendering").
pub fn pcg(v: u32) -> u32 {
    let state = v.wrapping_mul(747796405).wrapping_add(2891336453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277803737);
    (word >> 22) ^ word
}

pub fn hash3(a: u32, b: u32, c: u32) -> u32 {
    pcg(a ^ pcg(b ^ pcg(c)))
}

/// A hash mapped to [0, 1) with 24 bits, exactly representable in f32.
pub fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// The key of step `step`'s pixel permutation.
pub fn step_key(seed: u32, step: u32) -> u32 {
    hash3(seed, step, 0x5eed_0001)
}

/// The image a single-image step draws its rays from.
pub fn step_image(seed: u32, step: u32, n_images: u32) -> u32 {
    hash3(seed, step, 0x5eed_0002) % n_images.max(1)
}

/// The jitter of sample `s` of global ray `ray` in step `step`, in [0, 1).
pub fn jitter(seed: u32, step: u32, ray: u32, s: u32, n_samples: u32) -> f32 {
    unit(hash3(seed ^ 0x9e37_79b9, step, ray.wrapping_mul(n_samples).wrapping_add(s)))
}

/// Salts of the occupancy grid's draws (passed to `occupancy.wgsl` and `march.wgsl` as
/// overrides): a point's cell and position, its tries among occupied cells, a ray's start;
/// and of the sparsity prior's points (`sparsity.wgsl`): their tries, their positions.
pub const SALT_GRID_POINT: u32 = 0x0cc0_0001;
pub const SALT_GRID_OCCUPIED: u32 = 0x0cc0_0002;
pub const SALT_MARCH: u32 = 0x0cc0_0003;
pub const SALT_PRIOR: u32 = 0x0cc0_0004;
pub const SALT_PRIOR_OFFSET: u32 = 0x0cc0_0005;

/// The jitter in [0, 1) of training ray `ray`'s first marching position in step `step`.
pub fn march_jitter(seed: u32, step: u32, ray: u32) -> f32 {
    unit(hash3(seed ^ SALT_MARCH, step, ray))
}

/// The random background of global ray `ray` in step `step` (mirrored in `shaders/volume.wgsl`):
/// a uniform RGB in [0, 1)^3, one hash per channel. Training on it makes the field learn
/// transparency instead of baking one background colour into the scene.
pub fn background(seed: u32, step: u32, ray: u32) -> [f32; 3] {
    let key = seed ^ 0x6a09_e667;
    let c = ray.wrapping_mul(3);
    [0u32, 1, 2].map(|k| unit(hash3(key, step, c.wrapping_add(k))))
}

/// A bijection of [0, n) for i < n: a 4-round Feistel network on the smallest even-bit power
/// of two covering n, walked until it lands inside (the walk ends because i's cycle holds i).
pub fn permute(i: u32, n: u32, key: u32) -> u32 {
    debug_assert!(i < n || n <= 1, "permute({i}) outside [0, {n})");
    if n <= 1 {
        return 0;
    }
    let bits = 32 - (n - 1).leading_zeros();
    let half = bits.div_ceil(2);
    let mask = (1u32 << half) - 1;
    let mut x = i;
    loop {
        let mut l = x >> half;
        let mut r = x & mask;
        for round in 0..4u32 {
            let f = pcg(r ^ key ^ round.wrapping_mul(0x68e3_1da4)) & mask;
            let next = l ^ f;
            l = r;
            r = next;
        }
        x = (l << half) | r;
        if x < n {
            return x;
        }
    }
}

/// The `g`-th draw from [0, n) without replacement: every n draws cover [0, n) once, each
/// round in its own order (so a batch larger than n is drawn in rounds), as in the
/// reference's sampling without replacement.
pub fn draw(g: u32, n: u32, key: u32) -> u32 {
    let n = n.max(1);
    let round = g / n;
    let key = if round == 0 { key } else { hash3(key, round, 0x5eed_0003) };
    permute(g % n, n, key)
}

/// SplitMix64, for host-side choices (initial weights, procedural scenes).
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn permute_is_a_bijection() {
        for n in [1u32, 2, 3, 7, 100, 1000, 10_000, 65_537] {
            let mut seen = vec![false; n as usize];
            for i in 0..n {
                let p = permute(i, n, 12345 + n) as usize;
                assert!(!seen[p], "n={n}: {p} drawn twice");
                seen[p] = true;
            }
        }
    }

    #[test]
    fn draws_cover_every_value_once_per_round() {
        for n in [1u32, 5, 192, 1000] {
            for round in 0..3 {
                let mut seen = vec![false; n as usize];
                for i in 0..n {
                    let p = draw(round * n + i, n, 77) as usize;
                    assert!(!seen[p], "n={n} round {round}: {p} drawn twice");
                    seen[p] = true;
                }
            }
        }
    }

    #[test]
    fn unit_is_in_range() {
        for v in [0u32, 1, 255, 256, u32::MAX] {
            let u = unit(v);
            assert!((0.0..1.0).contains(&u), "{v} -> {u}");
        }
    }
}
