//! The plugin surface: plants and controllers.
//!
//! Physics is written once over a generic [`Scalar`] ([`Dynamics`], [`Control`])
//! and reached through one object-safe umbrella trait per concept ([`Plant`],
//! [`Controller`]) over the closed scalar set `f64`, [`Dual64`], [`Jet`].
//! Plants and controllers are immutable (`&self`, `Send + Sync`): the run state
//! (time, state, switching mode, buffers) belongs to the simulator.

use std::any::Any;
use std::fmt::Debug;

use crate::error::Error;
use crate::lanes::Batch;
use crate::scalar::{Dual64, Jet, Scalar};


/// State and input dimensions.
pub trait Dims {
    fn n_states(&self) -> usize;
    fn n_inputs(&self) -> usize;
}

/// The vector field $\dot x = F(t, x, u)$, written once for every scalar.
pub trait Dynamics<S: Scalar> {
    /// Writes $F(t, x, u)$ into `out` (`out.len() == x.len()`).
    fn xdot(&self, t: f64, x: &[S], u: &[S], out: &mut [S]);
}

/// A change of coordinates $y = \Phi(x)$ and of inputs $w = \Psi(x, u)$ that
/// brings a plant into a normal form (e.g. the chained form of seed 001 (16)),
/// so a controller written for the form drives the plant.
pub trait NormalForm: Send + Sync {
    /// The name of the form the coordinates belong to (e.g. `"chained"`).
    fn form(&self) -> &'static str;
    fn n_form_states(&self) -> usize;
    /// $y = \Phi(x)$. Returns `false` where the map is undefined (a singular configuration).
    fn to_form(&self, x: &[f64], y: &mut [f64]) -> bool;
    /// $x = \Phi^{-1}(y)$.
    fn from_form(&self, y: &[f64], x: &mut [f64]) -> bool;
    /// The plant input $u$ that produces form input $w$ at state $x$.
    fn input_to_plant(&self, x: &[f64], w: &[f64], u: &mut [f64]) -> bool;
    /// The form input $w$ produced by plant input $u$ at state $x$.
    fn input_to_form(&self, x: &[f64], u: &[f64], w: &mut [f64]) -> bool;
    /// A function whose zero set is where the form is singular (e.g. $\cos q_3$).
    fn singularity(&self, x: &[f64]) -> f64;
    /// Names of the form coordinates (e.g. `x1..x6`).
    fn form_state_names(&self) -> Vec<String>;
}

/// A plant: a typetag-serializable model the simulator and the controllers share.
///
/// Required: dimensions, names and the dynamics for the three scalars
/// (usually one generic `impl<S: Scalar> Dynamics<S>`). Everything else is an
/// optional capability with a default.
#[typetag::serde(tag = "type")]
pub trait Plant: Dims + Dynamics<f64> + Dynamics<Dual64> + Dynamics<Jet> + PlantBoilerplate + Debug + Send + Sync {
    fn state_names(&self) -> Vec<String>;
    fn input_names(&self) -> Vec<String>;
    /// Checks the parameters once, before anything runs.
    fn validate(&self) -> Result<(), Error> {
        Ok(())
    }
    /// The plant's own transformation into a normal form, if it has one.
    fn normal_form(&self) -> Option<&dyn NormalForm> {
        None
    }
    /// The plant's mechanical structure ($M$, $N$, $B$, the actuation split), if it is a mechanical system.
    fn as_lagrangian(&self) -> Option<&dyn crate::mechanics::Lagrangian> {
        None
    }
    /// The dynamics on [`Batch`] lanes, for the sweep's batched integrator. A
    /// plant written as one generic `impl<S: Scalar> Dynamics<S>` offers it with
    /// `Some(self)`, provided the code never branches on [`Scalar::re`] nor
    /// reads `t` (lanes are at different times; `t` is passed as NaN).
    fn on_lanes(&self) -> Option<&dyn Dynamics<Batch>> {
        None
    }
    /// Builds the state vector from a scenario's `[initial]` table: `q`/`qdot`
    /// for mechanical plants, `x` otherwise. Default: `x` only.
    fn initial_state(&self, init: &InitialSpec) -> Result<Vec<f64>, Error> {
        let x = init.x.as_ref().ok_or_else(|| {
            Error::NotApplicable(format!("`initial.x` is missing: give the {} states of the plant", self.n_states()))
        })?;
        crate::error::require_vector("initial.x", x, self.n_states())?;
        Ok(x.clone())
    }
}

/// Implemented for every `Clone` plant: deep copies and downcasts behind
/// `dyn Plant`, so plugin authors need not write them.
pub trait PlantBoilerplate {
    fn clone_box(&self) -> Box<dyn Plant>;
    /// For controllers built for one concrete model (`downcast_ref`).
    fn as_any(&self) -> &dyn Any;
}

impl<T: Plant + Clone + 'static> PlantBoilerplate for T {
    fn clone_box(&self) -> Box<dyn Plant> {
        Box::new(self.clone())
    }
    fn as_any(&self) -> &dyn Any {
        self
    }
}

impl Clone for Box<dyn Plant> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}

/// The `[initial]` table of a scenario.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qdot: Option<Vec<f64>>,
}

/// The discrete state of a hybrid controller, owned by the simulator.
///
/// `memory` holds values a controller latches at a switch (e.g. a set point
/// fixed when a phase starts), so the controller itself stays immutable.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Mode {
    pub id: u32,
    pub memory: [f64; 4],
}

impl Mode {
    pub fn new(id: u32) -> Self {
        Mode { id, memory: [0.0; 4] }
    }
}

/// Distance-like value of a singular surface the run must not reach.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Singular {
    /// Zero on the surface; $|value| \le$ `singular_tol` counts as reached.
    pub value: f64,
    /// Which surface, for outcomes (e.g. `"x5 = 0"`).
    pub surface: &'static str,
}

/// Membership of a state in a controller's certificate sets.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Membership {
    /// In the sufficient set (seed 001: D).
    pub in_d: bool,
    /// In the exact set (seed 001: W, $z_3(t) \ne 0$ for all $t > 0$).
    pub in_w: bool,
    /// When the closed loop reaches the singular surface, if it does.
    pub singular_time: Option<f64>,
}

/// Direction in which a guard function must cross zero to fire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Crossing {
    /// From negative to positive.
    Rising,
    /// From positive to negative.
    Falling,
    Either,
}

/// A state feedback $u = \kappa(t, x, \text{mode})$ over a generic scalar.
pub trait Control<S: Scalar> {
    fn control(&self, t: f64, x: &[S], mode: &Mode, u: &mut [S]);
}

/// A controller: pure function of (t, x, mode) plus, for hybrid controllers,
/// guards and a mode update at events.
///
/// Required: the feedback on `f64` and the dimensions. A controller written
/// generically also offers itself on jets ([`Controller::on_jets`]) so the
/// Lie-derivative engine can differentiate the closed loop.
pub trait Controller: Control<f64> + Debug + Send + Sync {
    /// The same feedback on Taylor jets, where the controller is written generically.
    fn on_jets(&self) -> Option<&dyn Control<Jet>> {
        None
    }
    /// The same feedback on [`Batch`] lanes, so a sweep can integrate several
    /// samples at once. Offer it (`Some(self)`) only if the feedback is generic
    /// code that never branches on [`Scalar::re`] nor reads `t` (the lanes hold
    /// different states at different times; `t` is passed as NaN) and has no
    /// switching guards: then each lane reproduces the `f64` run bit for bit.
    fn on_lanes(&self) -> Option<&dyn Control<Batch>> {
        None
    }
    fn n_states(&self) -> usize;
    fn n_inputs(&self) -> usize;
    /// The state the closed loop is designed to reach, if it is not the origin
    /// (seed 002's robot rests at $q_e = [0, 0, 0, p_7/k_2]$). Convergence and the
    /// final error are measured from it.
    fn equilibrium(&self) -> Option<Vec<f64>> {
        None
    }
    /// Whether the controller switches modes (outputs then carry a `mode` column).
    fn is_switching(&self) -> bool {
        false
    }
    /// The mode to start in from state `x`.
    fn initial_mode(&self, _t: f64, _x: &[f64]) -> Mode {
        Mode::default()
    }
    /// Number of switching guards active in `mode`.
    fn n_guards(&self, _mode: &Mode) -> usize {
        0
    }
    /// Guard values in `mode`; a zero crossing in the guard's direction is a switch.
    fn guards(&self, _t: f64, _x: &[f64], _mode: &Mode, _out: &mut [f64]) {}
    fn guard_crossing(&self, _mode: &Mode, _index: usize) -> Crossing {
        Crossing::Either
    }
    /// The mode after guard `index` fired at `(t, x)`.
    fn on_guard(&self, _t: f64, _x: &[f64], mode: &Mode, _index: usize) -> Mode {
        *mode
    }
    /// A function of the state whose zero set is the controller's singular
    /// surface in `mode` (seed 001: $z_3 = x_5^{1/3}$), scaled so that
    /// $|s| \le$ the simulator's `singular_tol` means "reached".
    fn singular(&self, _t: f64, _x: &[f64], _mode: &Mode) -> Option<Singular> {
        None
    }
    /// [`Controller::singular`]'s value on [`Batch`] lanes, equal to it lane by
    /// lane bit for bit, for batched runs (`None`: evaluated lane by lane).
    fn singular_lanes(&self, _x: &[Batch], _mode: &Mode) -> Option<Batch> {
        None
    }
    /// Where `x` stands with respect to the controller's certificate sets
    /// (seed 001: D and W of (25)), if it has them.
    fn certify(&self, _x: &[f64]) -> Option<Membership> {
        None
    }
    /// A short label of `mode` for outputs.
    fn mode_name(&self, mode: &Mode) -> String {
        mode.id.to_string()
    }
    /// Names of the controller's transformed coordinates, if it has them.
    fn transformed_names(&self) -> Vec<String> {
        Vec::new()
    }
    /// The transformed coordinates at `x` (length of `transformed_names`).
    fn transformed(&self, _x: &[f64], _out: &mut [f64]) {}
}

/// A controller as a scenario describes it: deserialized unchecked, then
/// built once against the plant it will drive (checking gains, dimensions
/// and the plant's structure).
#[typetag::serde(tag = "type")]
pub trait ControllerSpec: Debug + Send + Sync {
    fn build(&self, plant: &dyn Plant) -> Result<Box<dyn Controller>, Error>;
}
