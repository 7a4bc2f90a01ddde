//! # nrfl-models
//!
//! Plants. Each is a plain parameter struct (defaults from the paper), its
//! physics written once over a generic scalar, registered with typetag under
//! the scenario name given in brackets:
//! - [`chained::Chained`] (`chained`): the chained systems of seed 001, (16) and (14);
//! - [`ppr::PprRobot`] (`ppr`): the PPR robot of seed 001, (30)-(33).

pub mod chained;
pub mod ppr;

pub use chained::Chained;
pub use ppr::PprRobot;
