//! The varied coordinates of a sweep and where its samples lie.

use crate::sampling::{Sampler, UnitCube};

use super::SweepError;

/// The sampled box: named axes with bounds, a [`Sampler`], the sample count
/// and a seed. Sample $i$'s values depend only on (sampler, n, seed, $i$):
/// $v_k = \text{lower}_k + u_k(\text{upper}_k - \text{lower}_k)$ with $u$ the
/// sampler's point $i$ in the unit cube (a grid includes both ends).
#[derive(Debug, Clone)]
pub struct Space {
    pub names: Vec<String>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub sampler: Sampler,
    pub n: u64,
    pub seed: u64,
}

impl Space {
    /// `n` samples placed by `sampler` (seed 0); add axes with [`Space::axis`].
    pub fn new(sampler: Sampler, n: u64) -> Self {
        Space { names: Vec::new(), lower: Vec::new(), upper: Vec::new(), sampler, n, seed: 0 }
    }

    /// A varied coordinate named `name` over `[lower, upper]`.
    pub fn axis(mut self, name: &str, lower: f64, upper: f64) -> Self {
        self.names.push(name.to_string());
        self.lower.push(lower);
        self.upper.push(upper);
        self
    }

    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    pub fn dim(&self) -> usize {
        self.names.len()
    }

    /// Checks the space once and binds its sampler.
    pub(crate) fn bind(&self) -> Result<UnitCube, SweepError> {
        let d = self.names.len();
        if self.n == 0 {
            return Err(SweepError::Invalid("`sweep.n` must be at least 1".into()));
        }
        if d == 0 {
            return Err(SweepError::Invalid("`sweep.vary` is empty: name at least one state coordinate or parameter".into()));
        }
        if self.lower.len() != d || self.upper.len() != d {
            return Err(SweepError::Invalid(format!(
                "`sweep.lower` and `sweep.upper` need {d} entries (one per `sweep.vary` name), got {} and {}",
                self.lower.len(),
                self.upper.len()
            )));
        }
        for k in 0..d {
            let (lo, hi) = (self.lower[k], self.upper[k]);
            if !lo.is_finite() || !hi.is_finite() {
                return Err(SweepError::Invalid(format!("`sweep.lower[{k}]`/`sweep.upper[{k}]` ({}) must be finite", self.names[k])));
            }
            if lo > hi {
                return Err(SweepError::Invalid(format!(
                    "`sweep.lower[{k}]` = {lo} > `sweep.upper[{k}]` = {hi} for `{}`: swap them",
                    self.names[k]
                )));
            }
        }
        if let Some(k) = (0..d).find(|&k| self.names[..k].contains(&self.names[k])) {
            return Err(SweepError::Invalid(format!("`sweep.vary` names `{}` twice", self.names[k])));
        }
        UnitCube::new(self.sampler, self.n, d, self.seed).map_err(|e| SweepError::Invalid(e.to_string()))
    }

    /// The values of sample `i` given the bound sampler.
    pub(crate) fn values(&self, cube: &UnitCube, i: u64) -> Vec<f64> {
        let mut u = vec![0.0; self.names.len()];
        cube.point(i, &mut u);
        u.iter().enumerate().map(|(k, &t)| lerp(self.lower[k], self.upper[k], t)).collect()
    }

    /// The index range of shard `k` of `n_shards` (1-based): contiguous, so the
    /// shards in order are the single run.
    pub fn shard_range(&self, k: u64, n_shards: u64) -> Result<std::ops::Range<u64>, SweepError> {
        if n_shards == 0 || k == 0 || k > n_shards {
            return Err(SweepError::Invalid(format!("shard {k}/{n_shards}: need 1 <= K <= N")));
        }
        let n = self.n as u128;
        Ok(((n * (k as u128 - 1) / n_shards as u128) as u64)..((n * k as u128 / n_shards as u128) as u64))
    }
}

/// $\text{lower} + t(\text{upper} - \text{lower})$, also for boxes wider than
/// the largest f64 (bounds of opposite sign near $\pm 10^{308}$), where the
/// width overflows to infinity; the usual form otherwise, so that grid values
/// keep their exact bits.
pub(crate) fn lerp(lower: f64, upper: f64, t: f64) -> f64 {
    let width = upper - lower;
    if width.is_finite() { lower + t * width } else { lower * (1.0 - t) + upper * t }
}
