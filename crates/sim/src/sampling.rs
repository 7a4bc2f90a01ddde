//! Samplers of the unit cube $[0, 1)^d$ with random access: sample $i$ depends
//! only on (seed, $i$), so results are identical for any thread count or shard
//! split.
//!
//! - [`Sampler::Grid`]: a tensor grid including both ends, first dimension fastest;
//! - [`Sampler::Uniform`]: ChaCha8 with one stream per sample (`set_stream(i)`);
//! - [`Sampler::Sobol`]: Sobol points (Joe-Kuo direction numbers) with a random
//!   digital shift per (seed, dimension);
//! - [`Sampler::Lhs`]: Latin hypercube, one pseudo-random permutation of the $n$
//!   strata per dimension, evaluated in $O(1)$ memory by a keyed Feistel network
//!   with cycle walking.
//!
//! Sobol and LHS are written by hand: `sobol_burley` (the pick in CRATES.md) only
//! addresses $2^{16}$ samples, the `sobol` crate is a sequential iterator (no
//! random access by index), and no maintained crate does Latin hypercubes.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// How sample points are placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Sampler {
    Grid,
    #[default]
    Uniform,
    Sobol,
    Lhs,
}

/// Most dimensions the Sobol sampler supports.
pub const SOBOL_MAX_DIM: usize = 16;

/// Joe-Kuo (new-joe-kuo-6.21201) primitive polynomials for dimensions 2..=16:
/// (degree s, coefficients a, initial direction numbers m_1..m_s). Dimension 1
/// is the van der Corput sequence.
const JOE_KUO: [(u32, u32, &[u32]); SOBOL_MAX_DIM - 1] = [
    (1, 0, &[1]),
    (2, 1, &[1, 3]),
    (3, 1, &[1, 3, 1]),
    (3, 2, &[1, 1, 1]),
    (4, 1, &[1, 1, 3, 3]),
    (4, 4, &[1, 3, 5, 13]),
    (5, 2, &[1, 1, 5, 5, 17]),
    (5, 4, &[1, 1, 5, 5, 5]),
    (5, 7, &[1, 1, 7, 11, 19]),
    (5, 11, &[1, 1, 5, 1, 1]),
    (5, 13, &[1, 1, 1, 3, 11]),
    (5, 14, &[1, 3, 5, 5, 31]),
    (6, 1, &[1, 3, 3, 9, 7, 49]),
    (6, 13, &[1, 1, 1, 15, 21, 21]),
    (6, 16, &[1, 3, 1, 13, 27, 49]),
];

const BITS: usize = 32;

/// Direction numbers $v_{j,k}$ (scaled to 32 bits) for one dimension.
fn direction_numbers(dim: usize) -> [u32; BITS] {
    let mut v = [0u32; BITS];
    if dim == 0 {
        for (k, vk) in v.iter_mut().enumerate() {
            *vk = 1u32 << (BITS - 1 - k);
        }
        return v;
    }
    let (s, a, m) = JOE_KUO[dim - 1];
    let s = s as usize;
    for k in 0..s.min(BITS) {
        v[k] = m[k] << (BITS - 1 - k);
    }
    for k in s..BITS {
        let mut x = v[k - s] ^ (v[k - s] >> s);
        for j in 1..s {
            if (a >> (s - 1 - j)) & 1 == 1 {
                x ^= v[k - j];
            }
        }
        v[k] = x;
    }
    v
}

/// SplitMix64: a keyed hash for shifts and Feistel rounds.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A pseudo-random permutation of $\{0, \dots, n-1\}$ with random access:
/// a 4-round Feistel network on the smallest even bit width covering $n$,
/// with cycle walking to stay inside $[0, n)$.
#[derive(Debug, Clone, Copy)]
struct Permutation {
    n: u64,
    half_bits: u32,
    key: u64,
}

impl Permutation {
    fn new(n: u64, key: u64) -> Self {
        let bits = 64 - (n.max(2) - 1).leading_zeros();
        Permutation { n, half_bits: bits.div_ceil(2).max(1), key }
    }
    fn feistel(&self, x: u64) -> u64 {
        let mask = (1u64 << self.half_bits) - 1;
        let (mut l, mut r) = (x >> self.half_bits, x & mask);
        for round in 0..4u64 {
            let f = mix(r ^ self.key.wrapping_add(round.wrapping_mul(0xD1B5_4A32_D192_ED03))) & mask;
            (l, r) = (r, l ^ f);
        }
        (l << self.half_bits) | r
    }
    fn apply(&self, i: u64) -> u64 {
        let mut x = i;
        loop {
            x = self.feistel(x);
            if x < self.n {
                return x;
            }
        }
    }
}

/// A sampler bound to its size, dimension and seed.
#[derive(Debug, Clone)]
pub struct UnitCube {
    sampler: Sampler,
    n: u64,
    dim: usize,
    seed: u64,
    grid_per_dim: u64,
    sobol: Vec<[u32; BITS]>,
    shifts: Vec<u32>,
    lhs: Vec<Permutation>,
}

/// Why a sampler cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SamplerError {
    #[error("`sweep.n` must be at least 1")]
    Empty,
    #[error("`sweep.vary` is empty: name at least one coordinate or parameter")]
    NoDimensions,
    #[error("`sweep.n` = {n} is not a full grid over {dim} coordinates: use m^{dim} samples, e.g. {hint}")]
    NotAGrid { n: u64, dim: usize, hint: u64 },
    #[error("`sweep.vary`: the sobol sampler supports at most {SOBOL_MAX_DIM} varied coordinates, got {0}")]
    SobolDimension(usize),
    #[error("`sweep.n`: the sobol sampler supports at most 2^32 samples (use sampler = \"uniform\" or \"lhs\" beyond)")]
    SobolSize,
}

impl UnitCube {
    pub fn new(sampler: Sampler, n: u64, dim: usize, seed: u64) -> Result<Self, SamplerError> {
        if n == 0 {
            return Err(SamplerError::Empty);
        }
        if dim == 0 {
            return Err(SamplerError::NoDimensions);
        }
        let mut u = UnitCube { sampler, n, dim, seed, grid_per_dim: 0, sobol: vec![], shifts: vec![], lhs: vec![] };
        match sampler {
            Sampler::Grid => {
                let m = (n as f64).powf(1.0 / dim as f64).round().max(1.0) as u64;
                if m.checked_pow(dim as u32) != Some(n) {
                    let hint = m.max(2).saturating_pow(dim as u32);
                    return Err(SamplerError::NotAGrid { n, dim, hint });
                }
                u.grid_per_dim = m;
            }
            Sampler::Sobol => {
                if dim > SOBOL_MAX_DIM {
                    return Err(SamplerError::SobolDimension(dim));
                }
                if n > u32::MAX as u64 {
                    return Err(SamplerError::SobolSize);
                }
                u.sobol = (0..dim).map(direction_numbers).collect();
                u.shifts = (0..dim).map(|j| (mix(seed ^ mix(j as u64 + 1)) >> 32) as u32).collect();
            }
            Sampler::Lhs => {
                u.lhs = (0..dim).map(|j| Permutation::new(n, mix(seed.wrapping_add(mix(j as u64 + 17))))).collect();
            }
            Sampler::Uniform => {}
        }
        Ok(u)
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Point `i` in $[0, 1]^d$ (grid: both ends included; others: $[0, 1)$).
    pub fn point(&self, i: u64, out: &mut [f64]) {
        match self.sampler {
            Sampler::Grid => {
                let m = self.grid_per_dim;
                let mut rest = i;
                for v in out.iter_mut().take(self.dim) {
                    let k = rest % m;
                    rest /= m;
                    *v = if m == 1 { 0.5 } else { k as f64 / (m - 1) as f64 };
                }
            }
            Sampler::Uniform => {
                let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
                rng.set_stream(i);
                for v in out.iter_mut().take(self.dim) {
                    *v = (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
                }
            }
            Sampler::Sobol => {
                for (j, v) in out.iter_mut().take(self.dim).enumerate() {
                    let mut x = 0u32;
                    let mut bits = i as u32;
                    let mut k = 0;
                    while bits != 0 {
                        if bits & 1 == 1 {
                            x ^= self.sobol[j][k];
                        }
                        bits >>= 1;
                        k += 1;
                    }
                    *v = (x ^ self.shifts[j]) as f64 / 4294967296.0;
                }
            }
            Sampler::Lhs => {
                for (j, v) in out.iter_mut().take(self.dim).enumerate() {
                    let stratum = self.lhs[j].apply(i);
                    let jitter =
                        (mix(self.seed ^ mix(i.wrapping_mul(31).wrapping_add(j as u64))) >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
                    *v = (stratum as f64 + jitter) / self.n as f64;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lhs_has_one_point_per_stratum_in_every_dimension() {
        for n in [1u64, 7, 100, 1000] {
            let u = UnitCube::new(Sampler::Lhs, n, 3, 42).unwrap();
            let mut seen = vec![vec![false; n as usize]; 3];
            let mut p = [0.0; 3];
            for i in 0..n {
                u.point(i, &mut p);
                for j in 0..3 {
                    let s = (p[j] * n as f64).floor() as usize;
                    assert!(!seen[j][s], "n={n}: stratum {s} of dim {j} twice");
                    seen[j][s] = true;
                }
            }
        }
    }

    /// The first $2^m$ Sobol points stratify each dimension into $2^m$ intervals,
    /// and dimensions 1-2 form a (0, m, 2)-net: one point per elementary box.
    #[test]
    fn sobol_points_are_nets() {
        let m = 8;
        let n = 1u64 << m;
        let u = UnitCube::new(Sampler::Sobol, n, SOBOL_MAX_DIM, 0).unwrap();
        let unshifted = |i: u64, j: usize| {
            let mut p = vec![0.0; SOBOL_MAX_DIM];
            u.point(i, &mut p);
            // undo the digital shift to test the net itself
            let x = (p[j] * 4294967296.0) as u32 ^ u.shifts[j];
            x as f64 / 4294967296.0
        };
        for j in 0..SOBOL_MAX_DIM {
            let mut seen = vec![false; n as usize];
            for i in 0..n {
                let s = (unshifted(i, j) * n as f64) as usize;
                assert!(!seen[s], "dim {j}: stratum {s} twice");
                seen[s] = true;
            }
        }
        for a in 0..=m {
            let (nx, ny) = (1usize << a, 1usize << (m - a));
            let mut seen = vec![false; n as usize];
            for i in 0..n {
                let cx = (unshifted(i, 0) * nx as f64) as usize;
                let cy = (unshifted(i, 1) * ny as f64) as usize;
                assert!(!seen[cx * ny + cy], "box {cx},{cy} of {nx}x{ny} twice");
                seen[cx * ny + cy] = true;
            }
        }
    }

    #[test]
    fn grid_includes_both_ends_and_rejects_non_grids() {
        let u = UnitCube::new(Sampler::Grid, 9, 2, 0).unwrap();
        let mut p = [0.0; 2];
        u.point(0, &mut p);
        assert_eq!(p, [0.0, 0.0]);
        u.point(5, &mut p);
        assert_eq!(p, [1.0, 0.5]);
        u.point(8, &mut p);
        assert_eq!(p, [1.0, 1.0]);
        assert!(matches!(UnitCube::new(Sampler::Grid, 10, 2, 0), Err(SamplerError::NotAGrid { .. })));
    }

    /// Sample i depends on (seed, i) only; the uniform stream has the right mean.
    #[test]
    fn samples_are_random_access_and_plausible() {
        for s in [Sampler::Uniform, Sampler::Sobol, Sampler::Lhs] {
            let u = UnitCube::new(s, 4096, 4, 7).unwrap();
            let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
            u.point(1234, &mut a);
            u.point(17, &mut b);
            u.point(1234, &mut b);
            assert_eq!(a, b);
            let mut mean = 0.0;
            for i in 0..4096 {
                u.point(i, &mut a);
                assert!(a.iter().all(|v| (0.0..1.0).contains(v)));
                mean += a[2];
            }
            // 4096 uniforms: sd of the mean 0.0045; 5 sd
            assert!((mean / 4096.0 - 0.5).abs() < 0.023, "{s:?}: {mean}");
        }
        let (u1, u2) = (UnitCube::new(Sampler::Uniform, 10, 2, 1).unwrap(), UnitCube::new(Sampler::Uniform, 10, 2, 2).unwrap());
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        u1.point(3, &mut a);
        u2.point(3, &mut b);
        assert_ne!(a, b);
    }
}
