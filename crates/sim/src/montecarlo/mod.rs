//! Monte Carlo maps of where a controller works: many independent runs,
//! reproducible to the byte, in parallel, streamed to disk, resumable,
//! shardable across machines.
//!
//! A sweep is three things:
//! - a [`Space`]: the varied coordinates (names, bounds), a [`Sampler`], the
//!   sample count and a seed; sample $i$ depends only on (seed, $i$);
//! - a [`CaseFactory`]: turns a sample's values into a [`Case`] (plant,
//!   controller, initial state, run settings). [`StateSweep`] varies initial
//!   states of one fixed plant and controller (optionally completing each
//!   start with an [`InitialGenerator`], e.g. [`StaticBalance`]); any closure
//!   `Fn(&[f64]) -> Result<Case, String>` varies anything else;
//! - what to do with the rows ([`Row`], one per sample, with a typed
//!   [`Verdict`]): collect them ([`MonteCarlo::collect`]), stream them to a
//!   CSV file with shards and resume ([`MonteCarlo::to_csv`]), refine a 2-D
//!   grid near the basin boundary ([`MonteCarlo::refine`]), summarize them
//!   ([`Summary`], with a Wilson interval for the basin fraction).
//!
//! [`merge`] joins shard files into exactly the single-run file;
//! [`MonteCarlo::case`] rebuilds any sample for a replay.
//!
//! ```
//! use std::sync::Arc;
//! use nrfl_core::{Controller, Control, Dims, Dynamics, Mode, Plant, Scalar};
//! use nrfl_sim::montecarlo::{MonteCarlo, Space, StateSweep};
//! use nrfl_sim::{Sampler, SimConfig};
//!
//! // A double integrator under u = -x1 - 2 x2 (poles at -1, -1).
//! #[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
//! struct Double;
//! impl Dims for Double { fn n_states(&self) -> usize { 2 } fn n_inputs(&self) -> usize { 1 } }
//! impl<S: Scalar> Dynamics<S> for Double {
//!     fn xdot(&self, _t: f64, x: &[S], u: &[S], out: &mut [S]) { out[0] = x[1]; out[1] = u[0]; }
//! }
//! #[typetag::serde(name = "doc-double-integrator")]
//! impl Plant for Double {
//!     fn state_names(&self) -> Vec<String> { vec!["x1".into(), "x2".into()] }
//!     fn input_names(&self) -> Vec<String> { vec!["u".into()] }
//! }
//! #[derive(Debug)]
//! struct Pd;
//! impl Control<f64> for Pd {
//!     fn control(&self, _t: f64, x: &[f64], _m: &Mode, u: &mut [f64]) { u[0] = -x[0] - 2.0 * x[1]; }
//! }
//! impl Controller for Pd { fn n_states(&self) -> usize { 2 } fn n_inputs(&self) -> usize { 1 } }
//!
//! let sim = SimConfig { t_end: 40.0, ..SimConfig::default() };
//! let factory = StateSweep::new(Arc::new(Double), Arc::new(Pd), vec![0.0, 0.0], sim)?;
//! let space = Space::new(Sampler::Sobol, 256).axis("x1", -3.0, 3.0).axis("x2", -3.0, 3.0);
//! let mc = MonteCarlo::new(factory, space)?.threads(2);
//! let summary = mc.summary()?;
//! assert_eq!(summary.n, 256);
//! assert_eq!(summary.basin_fraction, 1.0); // a linear Hurwitz loop converges from everywhere
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod case;
mod csv;
mod engine;
mod parallel;
mod refine;
mod row;
mod space;
mod summary;

pub use case::{Case, CaseFactory, InitialGenerator, StateSweep, StaticBalance};
pub use csv::{CsvOptions, RowReader, fnv1a, merge, merge_expecting, read_rows, same_file, summarize_file};
pub use engine::{MAX_THREADS, MonteCarlo};
pub use parallel::{Z95, run_ordered, run_ordered_batches, wilson_interval};
pub use refine::Refinement;
pub use row::{Row, Verdict};
pub use space::Space;
pub use summary::{MAX_COUNTEREXAMPLES, Summary, SummaryBuilder};

pub use crate::sampling::Sampler;

/// Why a sweep cannot run or its files cannot be used: every message names
/// the setting or file to fix.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error("{0}")]
    Invalid(String),
    #[error("`{path}`: {reason}")]
    File { path: String, reason: String },
    #[error("`{path}`: {source}")]
    Io { path: String, source: std::io::Error },
    /// The cancel flag of [`MonteCarlo::cancel_on`] was set.
    #[error("the sweep was interrupted")]
    Interrupted,
}

impl SweepError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        SweepError::Io { path: path.display().to_string(), source }
    }
    pub(crate) fn file(path: &std::path::Path, reason: impl Into<String>) -> Self {
        SweepError::File { path: path.display().to_string(), reason: reason.into() }
    }
}
