//! # nrfl-core
//!
//! The foundation of nrfl: the closed scalar set (`f64`, [`Dual64`], [`Jet`];
//! [`DualJet`], a dual over jets, for energies differentiated on jets),
//! the [`Plant`] / [`Controller`] plugin traits, the Lie-derivative engine
//! ([`lie`]), linear design helpers ([`hurwitz`]), exact real-root counting
//! ([`poly`]) and the error type for bad input.

pub mod dual_jet;
pub mod error;
pub mod hurwitz;
pub mod jet;
pub mod lanes;
pub mod lie;
pub mod linalg;
pub mod mechanics;
pub mod poly;
pub mod scalar;
pub mod structure;
pub mod system;

pub use dual_jet::DualJet;
pub use error::Error;
pub use jet::Jet;
pub use lanes::{Batch, Lanes, LANES};
pub use scalar::{Dual64, Scalar};
pub use structure::{Assumption1Of, CascadeDims, CascadeForm, CascadeOf};
pub use system::{
    initial_mode, mode_name, n_guards, singular_at, Certificate, Control, Controller, ControllerSpec, Coordinates, Crossing,
    Dims, Dynamics, Mode, NormalForm, Plant, PlantBoilerplate, Singular, SingularSurface, Switching,
};
