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
/// brings a plant into a normal form (e.g. the chained form of the chained-form paper's (16)),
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
    /// The maps a controller applies at every call ([`FormMapsOf`]) on the
    /// tracing scalar: then a controller driving the plant through the form
    /// traces into one tape with the plant, and its sweeps run on lanes. Offer
    /// it with `Some(self)` from one generic `impl<S: Scalar> FormMapsOf<S>`
    /// (branch-free code: the run's singular monitor stops before the form's
    /// singular configurations), as [`Plant::on_symbols`] offers the dynamics.
    fn on_symbols(&self) -> Option<&dyn FormMapsOf<crate::trace::Sym>> {
        None
    }
}

/// The two maps of a [`NormalForm`] that a controller through the form applies
/// at every call, on any scalar: [`NormalForm::to_form`] and
/// [`NormalForm::input_to_plant`], the same operations, without their tests for
/// a singular configuration.
pub trait FormMapsOf<S> {
    /// $y = \Phi(x)$.
    fn map_to_form(&self, x: &[S], y: &mut [S]);
    /// The plant input $u$ that produces form input $w$ at state $x$.
    fn map_input_to_plant(&self, x: &[S], w: &[S], u: &mut [S]);
}

/// A plant: a typetag-serializable model the simulator and the controllers share.
///
/// Required: dimensions, names and the dynamics for the three scalars
/// (usually one generic `impl<S: Scalar> Dynamics<S>`). Everything else is an
/// optional *capability*, offered by returning `Some(self)`: a controller
/// family reaches the structure it needs only through these, so a plant
/// written outside nrfl gets every family whose structure it offers.
#[typetag::serde(tag = "type")]
pub trait Plant: Dims + Dynamics<f64> + Dynamics<Dual64> + Dynamics<Jet> + PlantBoilerplate + Debug + Send + Sync {
    fn state_names(&self) -> Vec<String>;
    fn input_names(&self) -> Vec<String>;
    /// Checks the parameters once, before anything runs.
    fn validate(&self) -> Result<(), Error> {
        Ok(())
    }
    /// The plant's own transformation into a normal form, if it has one
    /// (the PPR robot into the chained form (16) of the chained-form paper).
    fn normal_form(&self) -> Option<&dyn NormalForm> {
        None
    }
    /// The chain orders $(r_1, \dots, r_l)$ if the plant *is* a chained system
    /// (14) of the chained-form paper in its own state (`[2, 2, 2]`: the system (16)).
    fn chained_orders(&self) -> Option<Vec<usize>> {
        None
    }
    /// The plant's mechanical structure ($M$, $N$, $B$, the actuation split), if it is a mechanical system.
    fn as_lagrangian(&self) -> Option<&dyn crate::mechanics::Lagrangian> {
        None
    }
    /// The second-order cascade form of the linearization paper's (4) / the backstepping paper's (6)-(7), with
    /// the map between the plant's state and the cascade state
    /// ([`crate::structure::CascadeForm`]): what `cascade-linearizing` and
    /// `triangular-backstepping` need.
    fn cascade_form(&self) -> Option<&(dyn crate::structure::CascadeForm + 'static)> {
        None
    }
    /// The dynamics on [`Batch`] lanes, for the sweep's batched integrator. A
    /// plant written as one generic `impl<S: Scalar> Dynamics<S>` offers it with
    /// `Some(self)`, provided the code never branches on [`Scalar::re`] nor
    /// reads `t` (lanes are at different times; `t` is passed as NaN).
    fn on_lanes(&self) -> Option<&dyn Dynamics<Batch>> {
        None
    }
    /// The dynamics on [`crate::trace::Sym`], so that they can be traced once
    /// into a [`crate::trace::Tape`] of $(x, u)$ ([`crate::trace::trace_dynamics`]).
    /// A sweep over a model parameter then evaluates every lane's own plant
    /// as one run of one program (each lane with its own constants) instead of
    /// lane by lane. Offer it with `Some(self)` under the same promise as
    /// [`Plant::on_lanes`]: generic code that does not branch on a value nor
    /// read `t` (code that does is detected at trace time, and the plant then
    /// runs on `f64`).
    fn on_symbols(&self) -> Option<&dyn Dynamics<crate::trace::Sym>> {
        None
    }
}

/// Implemented for every `Clone` plant: deep copies behind `dyn Plant`, so
/// plugin authors need not write them.
pub trait PlantBoilerplate {
    fn clone_box(&self) -> Box<dyn Plant>;
    /// The concrete type, for tests and user code that know it. nrfl's own
    /// controllers never downcast: they use the capabilities of [`Plant`].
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

/// The discrete state of a hybrid controller, owned by the simulator.
///
/// `memory` holds values a controller latches at a switch (e.g. a set point
/// fixed when a phase starts, or a planned path's coefficients fixed at the
/// start), so the controller itself stays immutable.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Mode {
    pub id: u32,
    pub memory: [f64; MODE_MEMORY],
}

/// Values a [`Mode`] can latch: 18 holds the start time, the horizon and the 16
/// coefficients of a backstepping path on the longest chain a [`Jet`] supports.
pub const MODE_MEMORY: usize = 18;

impl Mode {
    pub fn new(id: u32) -> Self {
        Mode { id, memory: [0.0; MODE_MEMORY] }
    }

    /// Mode `id` with `values` latched in the first slots of its memory (the rest 0;
    /// values past [`MODE_MEMORY`] are dropped).
    pub fn with_memory(id: u32, values: &[f64]) -> Self {
        let mut m = Mode::new(id);
        let k = values.len().min(MODE_MEMORY);
        m.memory[..k].copy_from_slice(&values[..k]);
        m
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

/// A controller: a pure state feedback $u = \kappa(t, x, \text{mode})$.
///
/// Required: the feedback on `f64` ([`Control<f64>`]) and the dimensions.
/// Everything else is an optional capability, offered with `Some(self)`:
/// the same law on jets or lanes, hybrid switching, a singular surface the
/// run must stop at, certified sets, transformed coordinates for outputs.
pub trait Controller: Control<f64> + Debug + Send + Sync {
    fn n_states(&self) -> usize;
    fn n_inputs(&self) -> usize;
    /// The state the closed loop is designed to reach, if it is not the origin
    /// (the backstepping paper's robot rests at $q_e = [0, 0, 0, p_7/k_2]$). Convergence and the
    /// final error are measured from it.
    fn equilibrium(&self) -> Option<Vec<f64>> {
        None
    }
    /// The same feedback on Taylor jets, where the controller is written generically
    /// (so the Lie-derivative engine can differentiate the closed loop).
    fn on_jets(&self) -> Option<&dyn Control<Jet>> {
        None
    }
    /// The same feedback on [`Batch`] lanes, so a sweep can integrate several
    /// samples at once. Offer it (`Some(self)`) only if the feedback is generic
    /// code that never branches on [`Scalar::re`] nor reads `t` (the lanes hold
    /// different states at different times; `t` is passed as NaN) and is not
    /// switching: then each lane reproduces the `f64` run bit for bit.
    fn on_lanes(&self) -> Option<&dyn Control<Batch>> {
        None
    }
    /// The feedback as one straight-line program of the state: offer it only
    /// if, in the default mode, `control(t, x, &Mode::default(), u)` is
    /// `tape.eval([x, fixed])` bit for bit for every `t` and `x` (no switching,
    /// no time). A sweep that varies a model parameter builds a controller per
    /// sample; those whose tapes run the same program
    /// ([`crate::trace::Tape::same_program`]) share the lanes of one batched run,
    /// each lane with its own constants ([`crate::trace::LaneFile`]) and its
    /// own plant.
    fn straight_line(&self) -> Option<StraightLine<'_>> {
        None
    }
    /// The feedback as generic code on [`crate::trace::Sym`], so that a sweep
    /// can trace it together with the plant ([`Plant::on_symbols`]) into one
    /// closed-loop tape, without first tracing the law alone. Offer it
    /// (`Some(self)`) under the promise of [`Controller::straight_line`]: in the
    /// default mode, for every `t` and `x`, it performs the operations of
    /// `control` on `f64` (no switching, no time, no branch on a value; a
    /// branch is caught at trace time and the sample then runs unbatched). A
    /// parameter sweep builds a controller per sample, and each would
    /// otherwise trace and compile its law once more than it runs it; a
    /// controller offering this can trace its own tape lazily, at its first
    /// `f64` call.
    fn on_symbols(&self) -> Option<&dyn Control<crate::trace::Sym>> {
        None
    }
    /// Hybrid switching: modes, guards and the mode update at events.
    fn switching(&self) -> Option<&dyn Switching> {
        None
    }
    /// The surface where the feedback is undefined (the chained-form paper: $x_5 = 0$).
    fn singular_surface(&self) -> Option<&dyn SingularSurface> {
        None
    }
    /// Sets of initial states the theory certifies (the chained-form paper: D and W of (25)).
    fn certificate(&self) -> Option<&dyn Certificate> {
        None
    }
    /// The controller's transformed coordinates (for trajectory outputs).
    fn coordinates(&self) -> Option<&dyn Coordinates> {
        None
    }
    /// How the gains were chosen and the closed-loop poles they predict at the
    /// equilibrium (printed and checked by `nrfl check`).
    fn gain_design(&self) -> Option<crate::design::GainDesign> {
        None
    }
}

/// A controller's law as a tape ([`Controller::straight_line`]).
#[derive(Clone, Copy)]
pub struct StraightLine<'a> {
    /// Inputs: the state (all of it), then `fixed`; outputs: the plant's inputs.
    pub tape: &'a std::sync::Arc<crate::trace::Tape>,
    /// The trailing inputs this controller fixes (e.g. its gains).
    pub fixed: &'a [f64],
}

/// A hybrid controller's discrete part ([`Controller::switching`]).
pub trait Switching: Send + Sync {
    /// The mode to start in from state `x`.
    fn initial_mode(&self, t: f64, x: &[f64]) -> Mode;
    /// Number of switching guards active in `mode`.
    fn n_guards(&self, mode: &Mode) -> usize;
    /// Guard values in `mode`; a zero crossing in the guard's direction is a switch.
    fn guards(&self, t: f64, x: &[f64], mode: &Mode, out: &mut [f64]);
    fn guard_crossing(&self, _mode: &Mode, _index: usize) -> Crossing {
        Crossing::Either
    }
    /// The mode after guard `index` fired at `(t, x)`.
    fn on_guard(&self, t: f64, x: &[f64], mode: &Mode, index: usize) -> Mode;
    /// A short label of `mode` for outputs.
    fn mode_name(&self, mode: &Mode) -> String {
        mode.id.to_string()
    }
}

/// Where a controller's feedback is undefined ([`Controller::singular_surface`]).
pub trait SingularSurface: Send + Sync {
    /// A function of the state whose zero set is the singular surface in
    /// `mode` (the chained-form paper: $z_3 = x_5^{1/3}$, relative to $\lVert z\rVert$), scaled
    /// so that $|s| \le$ the simulator's `singular_tol` means "reached";
    /// `None` where the mode has none.
    fn singular(&self, t: f64, x: &[f64], mode: &Mode) -> Option<Singular>;
    /// [`SingularSurface::singular`]'s value on [`Batch`] lanes, equal to it lane
    /// by lane bit for bit, for batched runs (`None`: evaluated lane by lane).
    fn singular_lanes(&self, _x: &[Batch], _mode: &Mode) -> Option<Batch> {
        None
    }
}

/// Named sets of initial states with a guarantee from the theory
/// ([`Controller::certificate`]): the chained-form paper's D (sufficient) and W (exact) for
/// (25); another controller may certify a Lyapunov sublevel set.
pub trait Certificate: Send + Sync {
    /// The sets' names (sweep columns are `in_<name>` in lower case).
    fn sets(&self) -> Vec<String>;
    /// Membership of `x` in each set, in the order of [`Certificate::sets`].
    fn contains(&self, x: &[f64], out: &mut [bool]);
    /// When the closed loop from `x` reaches the singular surface, if the theory
    /// says (the chained-form paper's (26): the first zero of $z_3(t)$).
    fn singular_time(&self, _x: &[f64]) -> Option<f64> {
        None
    }
}

/// A controller's transformed coordinates ([`Controller::coordinates`]).
pub trait Coordinates: Send + Sync {
    fn names(&self) -> Vec<String>;
    /// The coordinates at `x` (length of `names`).
    fn transform(&self, x: &[f64], out: &mut [f64]);
}

/// The start mode of any controller (the default mode if it does not switch).
pub fn initial_mode(c: &dyn Controller, t: f64, x: &[f64]) -> Mode {
    c.switching().map_or_else(Mode::default, |s| s.initial_mode(t, x))
}

/// The singular value of any controller at `(t, x)` in `mode`, if it has a surface there.
pub fn singular_at(c: &dyn Controller, t: f64, x: &[f64], mode: &Mode) -> Option<Singular> {
    c.singular_surface().and_then(|s| s.singular(t, x, mode))
}

/// The number of guards of any controller in `mode` (0 if it does not switch).
pub fn n_guards(c: &dyn Controller, mode: &Mode) -> usize {
    c.switching().map_or(0, |s| s.n_guards(mode))
}

/// The label of `mode` for any controller.
pub fn mode_name(c: &dyn Controller, mode: &Mode) -> String {
    c.switching().map_or_else(|| mode.id.to_string(), |s| s.mode_name(mode))
}

/// A controller as a scenario describes it: deserialized unchecked, then
/// built once against the plant it will drive (checking gains, dimensions
/// and the plant's structure).
#[typetag::serde(tag = "type")]
pub trait ControllerSpec: Debug + Send + Sync {
    fn build(&self, plant: &dyn Plant) -> Result<Box<dyn Controller>, Error>;
}
