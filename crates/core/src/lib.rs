//! # nrfl-core
//!
//! The foundation of nrfl: the closed scalar set (`f64`, [`Dual64`], [`Jet`];
//! [`DualJet`], a dual over jets, for energies differentiated on jets),
//! the [`Plant`] / [`Controller`] plugin traits, the Lie-derivative engine
//! ([`lie`]), linear design helpers ([`hurwitz`]), exact real-root counting
//! ([`poly`]), tracing a generic function into a hash-consed expression
//! graph and a register tape that replays it on any scalar ([`trace`]), and
//! the error type for bad input.
//!
//! ## Physics written once, used three ways
//!
//! A model is one generic function of the scalar. On `f64` it is simulated,
//! on [`Dual64`] differentiated, on [`Jet`] Taylor-expanded: the
//! Lie-derivative engine ([`lie`]) gets $L_f^k h$ from one pass of jets along
//! the flow. For the pendulum $\ddot\theta = -\sin\theta$ with
//! $h = \theta$, $L_f h = \dot\theta$ and $L_f^2 h = -\sin\theta$:
//!
//! ```
//! use nrfl_core::{lie::lie_derivatives, Dual64, Jet, Scalar};
//!
//! fn pendulum<S: Scalar>(x: &[S], out: &mut [S]) {
//!     out[0] = x[1];
//!     out[1] = -x[0].sin();
//! }
//!
//! // simulated: the vector field at a state
//! let mut f = [0.0; 2];
//! pendulum(&[0.5, 0.2], &mut f);
//! assert_eq!(f, [0.2, -0.5f64.sin()]);
//!
//! // differentiated: d(xdot_2)/d(theta) = -cos(theta)
//! let mut d = [Dual64::from_re(0.0); 2];
//! pendulum(&[Dual64::new(0.5, 1.0), Dual64::from_re(0.2)], &mut d);
//! assert!((d[1].eps + 0.5f64.cos()).abs() < 1e-15);
//!
//! // Taylor-expanded: h, L_f h, L_f^2 h, L_f^3 h at (theta, theta') = (0.5, 0.2)
//! let lf = lie_derivatives(&|x: &[Jet], out: &mut [Jet]| pendulum(x, out), &|x: &[Jet]| x[0], &[0.5, 0.2], 3).unwrap();
//! let expect = [0.5, 0.2, -0.5f64.sin(), -0.5f64.cos() * 0.2]; // L_f^3 h = -cos(theta) theta'
//! for (a, b) in lf.iter().zip(expect) {
//!     assert!((a - b).abs() < 1e-14, "{lf:?}");
//! }
//! ```
//!
//! A [`Plant`] bundles such a model with its names and optional capabilities
//! (normal form, mechanical structure, cascade form, SIMD lanes); a
//! [`Controller`] is a feedback with optional capabilities (switching, a
//! singular surface, certified sets, transformed coordinates). `nrfl-sim`
//! simulates and sweeps them; `nrfl-models` and `nrfl-controllers` hold the
//! papers' instances.

pub mod design;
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
pub mod trace;

pub use dual_jet::DualJet;
pub use error::Error;
pub use jet::Jet;
pub use lanes::{Batch, LANES, Lanes, Vectorized, has_avx2};
pub use scalar::{Dual64, Scalar};
pub use structure::{Assumption1Of, CascadeDims, CascadeForm, CascadeOf, SymbolicForm};
pub use system::{
    Certificate, Control, Controller, ControllerSpec, Coordinates, Crossing, Dims, Dynamics, FormMapsOf, MODE_MEMORY, Mode, NormalForm,
    Plant, PlantBoilerplate, Singular, SingularSurface, StraightLine, Switching, initial_mode, mode_name, n_guards, singular_at,
};
pub use trace::{LaneFile, Scratch, Sym, Tape, TapeStats, TraceError, trace_dynamics};
