//! # nrfl-sim
//!
//! Simulation: [`ode`] (Runge-Kutta steppers with dense output and event
//! location), [`run`] (the hybrid run loop and its outcomes), [`sampling`]
//! (random-access samplers) and [`montecarlo`] (the Monte Carlo engine:
//! sweeps built in code, streamed, sharded, resumed, refined, summarized).

pub mod batch;
pub mod montecarlo;
pub mod ode;
pub mod run;
pub mod sampling;

pub use run::{Method, Outcome, Record, RunSummary, SimConfig, SimError, SimProblem, simulate};
pub use sampling::Sampler;

/// The plugin traits, so a user of the engine needs no other nrfl crate to name them.
pub use nrfl_core;
