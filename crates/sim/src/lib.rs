//! # nrfl-sim
//!
//! Simulation: [`ode`] (Runge-Kutta steppers with dense output and event
//! location), [`run`] (the hybrid run loop and its outcomes), [`sampling`]
//! (random-access samplers) and [`sweep`] (ordered parallel Monte Carlo).

pub mod batch;
pub mod ode;
pub mod run;
pub mod sampling;
pub mod sweep;

pub use run::{simulate, Method, Outcome, Record, RunSummary, SimConfig, SimError, SimProblem};
