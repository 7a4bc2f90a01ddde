//! Adaptive refinement of a 2-D grid sweep near the basin boundary.

use std::collections::{BTreeMap, BTreeSet};

use serde::Serialize;

use super::SweepError;
use super::case::CaseFactory;
use super::engine::MonteCarlo;
use super::parallel::run_ordered_batches;
use super::row::Row;
use crate::sampling::Sampler;

/// What a refinement simulated and found.
#[derive(Debug, Clone, Serialize)]
pub struct Refinement {
    pub levels: u32,
    pub full_grid: u64,
    pub simulated: u64,
    /// Area-weighted basin fraction over the leaf cells of the refinement.
    pub basin_area_fraction: f64,
}

/// Most levels of halving (a cell of the coarse lattice spans $2^{levels}$ grid steps).
pub const MAX_REFINE_LEVELS: u32 = 20;

impl<F: CaseFactory> MonteCarlo<F> {
    /// Checks that `levels` of refinement fit this sweep: a grid over exactly 2
    /// coordinates whose side $m = \sqrt n$ has $m - 1$ divisible by $2^{levels}$.
    pub fn check_refine(&self, levels: u32) -> Result<(), SweepError> {
        let sp = self.space();
        if sp.sampler != Sampler::Grid || sp.dim() != 2 {
            return Err(SweepError::Invalid("`sweep.refine` needs sampler = \"grid\" over exactly 2 coordinates".into()));
        }
        if levels == 0 || levels > MAX_REFINE_LEVELS {
            return Err(SweepError::Invalid(format!("`sweep.refine` = {levels}: use 1 to {MAX_REFINE_LEVELS} levels")));
        }
        let m = (sp.n as f64).sqrt().round() as u64;
        let step = 1u64 << levels;
        if m.checked_mul(m) != Some(sp.n) || m < 2 || !(m - 1).is_multiple_of(step) {
            let side = 4 * step + 1;
            return Err(SweepError::Invalid(format!(
                "`sweep.refine` = {levels}: the grid side m = sqrt(n) must satisfy (m - 1) divisible by 2^{levels}, e.g. n = {}",
                side.saturating_mul(side)
            )));
        }
        Ok(())
    }

    /// Quadtree refinement on the full grid: simulates the coarse lattice
    /// (every $2^{levels}$-th point), then halves every cell whose corners
    /// disagree (converged or not), `levels` times. Returns the simulated rows
    /// in index order and the area-weighted basin estimate.
    pub fn refine(&self, levels: u32) -> Result<(Vec<Row>, Refinement), SweepError> {
        self.check_refine(levels)?;
        let n = self.space().n;
        let m = (n as f64).sqrt().round() as u64;
        let idx = |a: u64, b: u64| a + b * m;
        let pool = self.pool()?;
        let mut rows: BTreeMap<u64, Row> = BTreeMap::new();
        let eval = |points: Vec<u64>, rows: &mut BTreeMap<u64, Row>| -> Result<(), SweepError> {
            let todo: Vec<u64> = points.into_iter().filter(|p| !rows.contains_key(p)).collect::<BTreeSet<_>>().into_iter().collect();
            let mut done = Vec::with_capacity(todo.len());
            let batch = |r: std::ops::Range<u64>| self.run_indices(&todo[r.start as usize..r.end as usize]);
            run_ordered_batches::<_, SweepError, _, _>(0..todo.len() as u64, self.chunk_size(), 64, &pool, batch, |_, r| {
                if self.cancelled() {
                    return Err(SweepError::Interrupted);
                }
                done.push(r);
                Ok(())
            })?;
            for r in done {
                rows.insert(r.index, r);
            }
            Ok(())
        };
        let mut step = 1u64 << levels;
        let coarse: Vec<u64> = (0..m).step_by(step as usize).flat_map(|b| (0..m).step_by(step as usize).map(move |a| idx(a, b))).collect();
        eval(coarse, &mut rows)?;
        let mut cells: Vec<(u64, u64)> =
            (0..m - 1).step_by(step as usize).flat_map(|b| (0..m - 1).step_by(step as usize).map(move |a| (a, b))).collect();
        let mut area_converged = 0.0;
        let total_area = ((m - 1) * (m - 1)) as f64;
        loop {
            let corners = |a: u64, b: u64, s: u64| [idx(a, b), idx(a + s, b), idx(a, b + s), idx(a + s, b + s)];
            let mut split = Vec::new();
            for &(a, b) in &cells {
                let k = corners(a, b, step).iter().filter(|i| rows[i].verdict.is_success()).count();
                if k == 0 || k == 4 || step == 1 {
                    area_converged += (step * step) as f64 * k as f64 / 4.0;
                } else {
                    split.push((a, b));
                }
            }
            if split.is_empty() || step == 1 {
                break;
            }
            let h = step / 2;
            let mut pts = Vec::new();
            let mut next = Vec::new();
            for &(a, b) in &split {
                for (da, db) in [(h, 0), (0, h), (h, h), (2 * h, h), (h, 2 * h)] {
                    pts.push(idx(a + da, b + db));
                }
                for (da, db) in [(0, 0), (h, 0), (0, h), (h, h)] {
                    next.push((a + da, b + db));
                }
            }
            eval(pts, &mut rows)?;
            cells = next;
            step = h;
        }
        let simulated = rows.len() as u64;
        let info = Refinement { levels, full_grid: n, simulated, basin_area_fraction: area_converged / total_area };
        Ok((rows.into_values().collect(), info))
    }
}
