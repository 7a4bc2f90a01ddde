//! What a sweep found: outcome counts, the basin fraction with its Wilson
//! interval, the certified sets' counts and their counterexamples.

use std::collections::BTreeMap;

use serde::Serialize;

use super::parallel::{Z95, wilson_interval};
use super::refine::Refinement;
use super::row::{Row, Verdict};

/// The counterexamples kept by index (the count is exact beyond).
pub const MAX_COUNTEREXAMPLES: usize = 1000;

/// A sweep's summary (`summary.json` of `nrfl sweep`).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub n: u64,
    pub outcomes: BTreeMap<String, u64>,
    /// Converged samples over all samples.
    pub basin_fraction: f64,
    pub basin_wilson95: (f64, f64),
    /// Starts in each certified set, as `in_<set>`.
    #[serde(flatten)]
    pub certified: BTreeMap<String, u64>,
    /// Samples in a certified set whose run failed (neither converged nor
    /// inconclusive): the first [`MAX_COUNTEREXAMPLES`] indices.
    pub counterexamples: Vec<u64>,
    pub n_counterexamples: u64,
    /// Samples in a certified set that ended without a verdict (horizon or step budget).
    pub inconclusive: u64,
    pub mean_rhs_evals: f64,
    pub simulated_this_run: u64,
    pub wall_time_s: f64,
    pub traj_per_s: f64,
    pub threads: usize,
    pub version: String,
    pub scenario_hash: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refinement: Option<Refinement>,
}

impl Summary {
    /// The converged samples.
    pub fn converged(&self) -> u64 {
        self.outcomes.get(Verdict::Converged.name()).copied().unwrap_or(0)
    }

    /// Records the run's speed.
    pub fn timing(&mut self, simulated: u64, wall_time_s: f64, threads: usize) {
        self.simulated_this_run = simulated;
        self.wall_time_s = wall_time_s;
        self.traj_per_s = if wall_time_s > 0.0 { simulated as f64 / wall_time_s } else { 0.0 };
        self.threads = threads;
    }
}

/// Builds a [`Summary`] row by row, in constant memory.
pub struct SummaryBuilder {
    sets: Vec<String>,
    s: Summary,
    rhs: f64,
}

impl SummaryBuilder {
    pub fn new(sets: &[String]) -> Self {
        let certified = sets.iter().map(|n| (format!("in_{}", n.to_lowercase()), 0)).collect();
        SummaryBuilder {
            sets: sets.to_vec(),
            s: Summary {
                n: 0,
                outcomes: BTreeMap::new(),
                basin_fraction: 0.0,
                basin_wilson95: (0.0, 1.0),
                certified,
                counterexamples: Vec::new(),
                n_counterexamples: 0,
                inconclusive: 0,
                mean_rhs_evals: 0.0,
                simulated_this_run: 0,
                wall_time_s: 0.0,
                traj_per_s: 0.0,
                threads: 0,
                version: env!("CARGO_PKG_VERSION").into(),
                scenario_hash: String::new(),
                refinement: None,
            },
            rhs: 0.0,
        }
    }

    pub fn add(&mut self, r: &Row) {
        let s = &mut self.s;
        s.n += 1;
        *s.outcomes.entry(r.verdict.name().to_string()).or_default() += 1;
        for (name, &inside) in self.sets.iter().zip(&r.certified) {
            if inside {
                *s.certified.entry(format!("in_{}", name.to_lowercase())).or_default() += 1;
            }
        }
        if r.certified.iter().any(|&b| b) {
            if r.verdict.is_inconclusive() {
                s.inconclusive += 1;
            } else if !r.verdict.is_success() {
                s.n_counterexamples += 1;
                if s.counterexamples.len() < MAX_COUNTEREXAMPLES {
                    s.counterexamples.push(r.index);
                }
            }
        }
        self.rhs += r.rhs_evals as f64;
    }

    pub fn finish(mut self) -> Summary {
        let s = &mut self.s;
        let k = s.converged();
        s.basin_fraction = if s.n > 0 { k as f64 / s.n as f64 } else { 0.0 };
        s.basin_wilson95 = wilson_interval(k, s.n, Z95);
        s.mean_rhs_evals = if s.n > 0 { self.rhs / s.n as f64 } else { 0.0 };
        self.s
    }
}
