//! # nrfl-sim
//!
//! Simulation: [`ode`] (Runge-Kutta steppers with dense output and event
//! location), [`run`] (the hybrid run loop and its outcomes).

pub mod ode;
pub mod run;

pub use run::{simulate, Method, Outcome, Record, RunSummary, SimConfig, SimError, SimProblem};
