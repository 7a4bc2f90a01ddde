//! The hybrid run loop: a continuous state under a (possibly switching)
//! controller, integrated segment by segment between located events.
//!
//! A run ends with an [`Outcome`], never an error: converged, left the
//! domain, non-finite, singular surface reached, horizon reached, step budget spent, switch limit,
//! chattering, solver failure. Errors ([`SimError`]) are for bad input only.

use std::cell::{Cell, RefCell};

use nrfl_core::{Controller, Crossing, Mode, Plant, Scratch, Tape, initial_mode, mode_name, n_guards, singular_at};
use serde::{Deserialize, Serialize};

use crate::ode::{
    AdaptiveConfig, Advance, Direction, Dop853, Dopri5, EventWorkspace, Guards, OdeSystem, Rk4, StepFailure, Stepper, advance,
};

/// Most inputs any plant may have (input buffers live on the stack).
pub const MAX_INPUTS: usize = 16;

/// The integrator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Dormand-Prince 5(4), adaptive.
    #[default]
    Dopri5,
    /// Dormand-Prince 8(5,3), adaptive.
    Dop853,
    /// Classic Runge-Kutta 4, fixed step `h`.
    Rk4,
}

/// The `[sim]` table of a scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    pub t_end: f64,
    pub rtol: f64,
    pub atol: f64,
    pub method: Method,
    /// Fixed step of `rk4`.
    pub h: f64,
    /// Largest step of the adaptive methods (guards are checked at step ends).
    pub h_max: Option<f64>,
    /// Converged when $\lVert x - x_e \rVert_2 \le$ `converge_tol`, $x_e$ the controller's
    /// equilibrium (the origin unless it says otherwise); 0 disables the stop.
    /// Unset (the default), it scales with the start:
    /// $\max(\text{converge\_rel}\,\lVert x_0 - x_e\rVert_2,\ 10^3\,\text{atol})$
    /// ([`SimConfig::converge_tol_for`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub converge_tol: Option<f64>,
    /// The relative convergence tolerance of the default (1e-6: six orders of
    /// magnitude closer to the equilibrium than the start).
    pub converge_rel: f64,
    /// Left the domain when $\lVert x \rVert_\infty >$ `domain_limit`.
    pub domain_limit: f64,
    /// A controller's singular surface is reached when its distance is below this.
    pub singular_tol: f64,
    /// Most mode switches before the run stops.
    pub max_switches: usize,
    /// Chattering: `chatter_count` switches within `chatter_window` seconds.
    pub chatter_count: usize,
    pub chatter_window: f64,
    /// Output sampling period (None: every accepted step).
    pub output_dt: Option<f64>,
    /// Most accepted steps per run: a run whose step size collapses (a stiff or
    /// chattering closed loop) ends as `solver_failure` at this cost, not later.
    pub max_steps: usize,
    /// The largest admissible input, $\lVert u \rVert_\infty$ (a torque or
    /// force budget, in the plant's units): a run whose input exceeds it at
    /// the start or at an accepted step's end stops there as `input_limit`.
    /// None (the default): no limit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_limit: Option<f64>,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            t_end: 20.0,
            rtol: 1e-8,
            atol: 1e-10,
            method: Method::Dopri5,
            h: 1e-3,
            h_max: None,
            converge_tol: None,
            converge_rel: 1e-6,
            domain_limit: 1e6,
            singular_tol: 1e-4,
            max_switches: 16,
            chatter_count: 4,
            chatter_window: 1e-3,
            output_dt: None,
            max_steps: 100_000,
            input_limit: None,
        }
    }
}

impl SimConfig {
    /// Checks the table once; messages name the key.
    pub fn validate(&self) -> Result<(), SimError> {
        let pos = |key: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { Err(SimError::Config { key, value: v, fix: "must be positive and finite" }) }
        };
        pos("sim.t_end", self.t_end)?;
        pos("sim.rtol", self.rtol)?;
        pos("sim.domain_limit", self.domain_limit)?;
        pos("sim.chatter_window", self.chatter_window)?;
        if self.method == Method::Rk4 {
            pos("sim.h", self.h)?;
        }
        if !(self.atol.is_finite() && self.atol >= 0.0) {
            return Err(SimError::Config { key: "sim.atol", value: self.atol, fix: "must be >= 0 and finite" });
        }
        if let Some(tol) = self.converge_tol
            && !(tol.is_finite() && tol >= 0.0)
        {
            return Err(SimError::Config { key: "sim.converge_tol", value: tol, fix: "must be >= 0 and finite (0 disables the stop)" });
        }
        if !(self.converge_rel.is_finite() && self.converge_rel > 0.0 && self.converge_rel < 1.0) {
            return Err(SimError::Config { key: "sim.converge_rel", value: self.converge_rel, fix: "must be in (0, 1)" });
        }
        if !(self.singular_tol.is_finite() && self.singular_tol >= 0.0) {
            return Err(SimError::Config { key: "sim.singular_tol", value: self.singular_tol, fix: "must be >= 0" });
        }
        if let Some(h) = self.h_max {
            pos("sim.h_max", h)?;
        }
        if let Some(dt) = self.output_dt {
            pos("sim.output_dt", dt)?;
            if self.t_end / dt > MAX_OUTPUT_ROWS {
                return Err(SimError::Config {
                    key: "sim.output_dt",
                    value: dt,
                    fix: "gives more than 10^7 output rows over sim.t_end: use a larger output_dt (or none, for every accepted step)",
                });
            }
        }
        if let Some(l) = self.input_limit {
            pos("sim.input_limit", l)?;
        }
        if self.max_steps == 0 {
            return Err(SimError::Config { key: "sim.max_steps", value: 0.0, fix: "must be at least 1" });
        }
        Ok(())
    }
}

/// Most trajectory rows `output_dt` may ask for (10^7 rows of a few states are
/// a few GB of CSV: beyond that a typo, not a plot).
pub const MAX_OUTPUT_ROWS: f64 = 1e7;

/// The absolute floor of the default convergence tolerance, in units of
/// `atol`: below ~1000 atol the integrator's absolute error control no
/// longer resolves the state's approach, so a verdict there would be noise.
pub const CONVERGE_ATOL_FLOOR: f64 = 1e3;

impl SimConfig {
    /// The convergence tolerance of a run from distance `d0` = $\lVert x_0 - x_e\rVert_2$:
    /// `converge_tol` if set, else $\max(\text{converge\_rel}\cdot d_0,\ 10^3\,\text{atol})$.
    /// A start at 50 from the equilibrium converges within 5e-5 (rtol 1e-8,
    /// atol 1e-10 resolve it), a start at 0.1 within 1e-7.
    pub fn converge_tol_for(&self, d0: f64) -> f64 {
        match self.converge_tol {
            Some(tol) => tol,
            None => (self.converge_rel * d0).max(CONVERGE_ATOL_FLOOR * self.atol),
        }
    }
}

/// Bad input to a run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("`{key}` = {value}: {fix}")]
    Config { key: &'static str, value: f64, fix: &'static str },
    #[error("the initial state has {got} entries, the plant {expected}")]
    Dimension { expected: usize, got: usize },
    #[error("the controller drives {controller} inputs of a plant with {plant}")]
    Inputs { plant: usize, controller: usize },
    #[error("initial state entry {index} is not finite ({value})")]
    NonFinite { index: usize, value: f64 },
    #[error("the initial state is outside the domain: max |x_i| = {value:e} > sim.domain_limit = {limit:e}")]
    OutsideDomain { value: f64, limit: f64 },
    #[error(
        "the initial state is on the controller's singular surface {surface} (distance {value:e} <= sim.singular_tol): move it off the surface"
    )]
    InitialSingular { surface: &'static str, value: f64 },
}

/// How a run ended: data, not an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Outcome {
    /// Within the convergence tolerance of the equilibrium, with no singular
    /// surface ahead as far as the controller's certificate tells.
    Converged,
    LeftDomain,
    NonFinite,
    /// The controller's singular surface was reached (within `singular_tol`),
    /// or its certificate says the closed loop reaches it from where the run
    /// converged numerically (the surface name then says "certified ahead").
    Singular {
        surface: String,
    },
    /// The run integrated its whole horizon `t_end` without another verdict
    /// (still converging slowly, oscillating, or drifting inside the domain).
    Horizon,
    /// The step budget `max_steps` ran out before `t_end` (a stiff or nearly
    /// singular closed loop).
    StepLimit,
    SwitchLimit,
    Chattering,
    SolverFailure {
        reason: String,
    },
    /// The input exceeded `sim.input_limit` (checked at the start and at
    /// every accepted step's end, so `t_final` is the end of the step where
    /// it first did).
    InputLimit,
}

impl Outcome {
    /// A short machine-friendly name (`converged`, `singular`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            Outcome::Converged => "converged",
            Outcome::LeftDomain => "left_domain",
            Outcome::NonFinite => "non_finite",
            Outcome::Singular { .. } => "singular",
            Outcome::Horizon => "horizon",
            Outcome::StepLimit => "step_limit",
            Outcome::SwitchLimit => "switch_limit",
            Outcome::Chattering => "chattering",
            Outcome::SolverFailure { .. } => "solver_failure",
            Outcome::InputLimit => "input_limit",
        }
    }

    /// Whether the run reached the equilibrium.
    pub fn is_success(&self) -> bool {
        matches!(self, Outcome::Converged)
    }
}

/// A mode switch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Switch {
    pub t: f64,
    pub from: String,
    pub to: String,
}

/// The result of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub outcome: Outcome,
    pub t_final: f64,
    pub switches: usize,
    pub switch_log: Vec<Switch>,
    pub final_state: Vec<f64>,
    /// $\lVert x - x_e \rVert_2$ at the end, $x_e$ the controller's equilibrium (usually the origin).
    pub final_norm: f64,
    pub max_abs_input: f64,
    pub n_rhs: u64,
    pub n_steps: u64,
    pub n_rejected: u64,
}

/// One recorded point of a trajectory.
pub struct Record<'a> {
    pub t: f64,
    pub x: &'a [f64],
    pub u: &'a [f64],
    pub mode: &'a Mode,
}

/// What to simulate: data only.
pub struct SimProblem<'a> {
    pub plant: &'a dyn Plant,
    pub controller: &'a dyn Controller,
    pub x0: &'a [f64],
    pub t0: f64,
}

/// The closed loop $\dot x = F(t, x, \kappa(t, x, \text{mode}))$ in one mode.
///
/// It remembers the input of its last evaluation (simulator-owned run state, not
/// model state): the FSAL stage of an accepted step is evaluated at the step's
/// end point, so recording the peak input there costs no second evaluation.
pub(crate) struct ClosedLoop<'a> {
    plant: &'a dyn Plant,
    controller: &'a dyn Controller,
    mode: Mode,
    n_inputs: usize,
    last_t: Cell<f64>,
    last_x: [Cell<f64>; MAX_STATES],
    last_u: [Cell<f64>; MAX_INPUTS],
    /// The controller and plant as one tape, where a batch traced it.
    tape: Option<TapeLoop<'a>>,
}

/// A closed loop's tape of $[x, \text{fixed}] \mapsto [u, \dot x]$ (the
/// sweep's per-sample lanes trace one, `batch::ClosedTape`), evaluated on
/// `f64`: the same operations as the controller's `control` followed by the
/// plant's `xdot` (the tracing contract), so a lane's scalar start and events
/// need neither the controller's own tape nor its jet code.
struct TapeLoop<'a> {
    tape: &'a Tape,
    fixed: &'a [f64],
    scratch: RefCell<Scratch<f64>>,
}

impl TapeLoop<'_> {
    fn eval(&self, x: &[f64], u: &mut [f64], dx: &mut [f64]) {
        let (n, m) = (x.len(), u.len());
        let mut inputs = [0.0; MAX_STATES + MAX_FIXED];
        let mut out = [0.0; MAX_INPUTS + MAX_STATES];
        let ok = n <= MAX_STATES && self.fixed.len() <= MAX_FIXED && dx.len() == n && {
            inputs[..n].copy_from_slice(x);
            inputs[n..n + self.fixed.len()].copy_from_slice(self.fixed);
            self.tape.eval(&inputs[..n + self.fixed.len()], &mut out[..m + n], &mut self.scratch.borrow_mut()).is_ok()
        };
        if !ok {
            out.fill(f64::NAN);
        }
        u.copy_from_slice(&out[..m]);
        dx.copy_from_slice(&out[m..m + dx.len()]);
    }
}

/// Fixed inputs of a closed-loop tape evaluated on `f64` (more: NaN, the run then ends non-finite).
const MAX_FIXED: usize = 64;

/// States beyond this are not cached (the cache is only an optimization).
pub(crate) const MAX_STATES: usize = 16;

impl<'a> ClosedLoop<'a> {
    pub(crate) fn new(plant: &'a dyn Plant, controller: &'a dyn Controller, mode: Mode, n_inputs: usize) -> Self {
        ClosedLoop {
            plant,
            controller,
            mode,
            n_inputs,
            last_t: Cell::new(f64::NAN),
            last_x: std::array::from_fn(|_| Cell::new(f64::NAN)),
            last_u: std::array::from_fn(|_| Cell::new(0.0)),
            tape: None,
        }
    }

    /// Evaluates the closed loop by its tape (inputs $[x, \text{fixed}]$,
    /// outputs $[u, \dot x]$), which must perform the controller's and the
    /// plant's `f64` operations in this mode.
    pub(crate) fn with_tape(mut self, tape: &'a Tape, fixed: &'a [f64]) -> Self {
        self.tape = Some(TapeLoop { tape, fixed, scratch: RefCell::new(Scratch::new()) });
        self
    }

    #[inline]
    fn input(&self, t: f64, x: &[f64], u: &mut [f64; MAX_INPUTS]) {
        let m = self.n_inputs;
        if self.last_t.get() == t && x.len() <= MAX_STATES && x.iter().zip(&self.last_x).all(|(a, b)| *a == b.get()) {
            for (o, c) in u[..m].iter_mut().zip(&self.last_u) {
                *o = c.get();
            }
            return;
        }
        match &self.tape {
            Some(tl) => {
                let mut dx = [0.0; MAX_STATES];
                tl.eval(x, &mut u[..m], &mut dx[..x.len().min(MAX_STATES)]);
            }
            None => self.controller.control(t, x, &self.mode, &mut u[..m]),
        }
    }
}

impl OdeSystem for ClosedLoop<'_> {
    fn dim(&self) -> usize {
        self.plant.n_states()
    }
    #[inline]
    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
        let m = self.n_inputs;
        let mut u = [0.0; MAX_INPUTS];
        match &self.tape {
            Some(tl) => tl.eval(x, &mut u[..m], dx),
            None => {
                self.controller.control(t, x, &self.mode, &mut u[..m]);
                self.plant.xdot(t, x, &u[..m], dx);
            }
        }
        if x.len() <= MAX_STATES {
            self.last_t.set(t);
            for (c, v) in self.last_x.iter().zip(x) {
                c.set(*v);
            }
            for (c, v) in self.last_u.iter().zip(&u[..m]) {
                c.set(*v);
            }
        }
    }
}

/// Guard layout: the controller's guards in the current mode, then the
/// singular-surface, convergence and domain monitors.
pub(crate) struct RunGuards<'a> {
    pub(crate) controller: &'a dyn Controller,
    pub(crate) mode: Mode,
    pub(crate) n_controller: usize,
    pub(crate) has_singular: bool,
    pub(crate) cfg: &'a SimConfig,
    /// The controller's equilibrium (empty: the origin).
    pub(crate) target: &'a [f64],
    /// This run's convergence tolerance ([`SimConfig::converge_tol_for`]; 0: off).
    pub(crate) converge_tol: f64,
}

/// $\lVert x - x_e \rVert_2$ with $x_e$ the controller's equilibrium (empty: the origin).
pub(crate) fn distance(x: &[f64], target: &[f64]) -> f64 {
    let d = if target.is_empty() {
        x.iter().map(|v| v * v).sum::<f64>().sqrt()
    } else {
        x.iter().zip(target).map(|(v, t)| (v - t) * (v - t)).sum::<f64>().sqrt()
    };
    if d.is_finite() || x.iter().any(|v| !v.is_finite()) {
        return d;
    }
    // the squares overflowed (|x| beyond ~1e154): scale by the largest entry
    // (only here, so every ordinary result keeps its bits)
    let diff = |i: usize| x[i] - target.get(i).copied().unwrap_or(0.0);
    let m = (0..x.len()).fold(0.0f64, |m, i| m.max(diff(i).abs()));
    m * (0..x.len()).map(|i| (diff(i) / m) * (diff(i) / m)).sum::<f64>().sqrt()
}

pub(crate) const MON_SINGULAR: usize = 0;
pub(crate) const MON_CONVERGED: usize = 1;
pub(crate) const MON_DOMAIN: usize = 2;

impl RunGuards<'_> {
    /// The three monitors (singular surface, convergence, domain) into `out[..3]`,
    /// given the controller's singular value at `x` (`None`: it has none).
    pub(crate) fn eval_monitors(&self, x: &[f64], singular: Option<f64>, out: &mut [f64]) {
        out[MON_SINGULAR] = singular.map_or(1.0, |s| s.abs() - self.cfg.singular_tol);
        out[MON_CONVERGED] = if self.converge_tol > 0.0 { distance(x, self.target) - self.converge_tol } else { 1.0 };
        out[MON_DOMAIN] = self.cfg.domain_limit - x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    }
}

impl Guards for RunGuards<'_> {
    fn n_guards(&self) -> usize {
        self.n_controller + 3
    }
    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]) {
        let nc = self.n_controller;
        if let Some(sw) = self.controller.switching() {
            sw.guards(t, x, &self.mode, &mut out[..nc]);
        }
        let singular = if self.has_singular { singular_at(self.controller, t, x, &self.mode).map(|s| s.value) } else { None };
        self.eval_monitors(x, singular, &mut out[nc..]);
    }
    fn direction(&self, i: usize) -> Direction {
        if i < self.n_controller {
            match self.controller.switching().map_or(Crossing::Either, |s| s.guard_crossing(&self.mode, i)) {
                Crossing::Rising => Direction::Rising,
                Crossing::Falling => Direction::Falling,
                Crossing::Either => Direction::Either,
            }
        } else {
            Direction::Falling
        }
    }
}

/// The steppers' settings from the `[sim]` table.
pub(crate) fn adaptive_config(cfg: &SimConfig) -> AdaptiveConfig {
    let mut ac = AdaptiveConfig { rtol: cfg.rtol, atol: cfg.atol, ..AdaptiveConfig::default() };
    if let Some(h) = cfg.h_max {
        ac.h_max = h;
    }
    ac.max_steps = cfg.max_steps;
    ac
}

fn make_stepper(cfg: &SimConfig, dim: usize) -> Box<dyn Stepper> {
    let ac = adaptive_config(cfg);
    match cfg.method {
        Method::Dopri5 => Box::new(Dopri5::new(dim, ac)),
        Method::Dop853 => {
            // The 7th-order interpolant's 3 extra stages are computed only for steps
            // with a guard crossing (prepare_dense in `advance`) or an output sample.
            let mut s = Dop853::new(dim, ac);
            s.set_eager_dense(cfg.output_dt.is_some());
            Box::new(s)
        }
        Method::Rk4 => Box::new(Rk4::new(dim, cfg.h).with_max_steps(cfg.max_steps)),
    }
}

/// Checks the problem once before a run.
pub fn check_problem(p: &SimProblem, cfg: &SimConfig) -> Result<(), SimError> {
    cfg.validate()?;
    let n = p.plant.n_states();
    if p.x0.len() != n {
        return Err(SimError::Dimension { expected: n, got: p.x0.len() });
    }
    if p.controller.n_inputs() != p.plant.n_inputs() || p.plant.n_inputs() > MAX_INPUTS {
        return Err(SimError::Inputs { plant: p.plant.n_inputs(), controller: p.controller.n_inputs() });
    }
    if let Some((index, &value)) = p.x0.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(SimError::NonFinite { index, value });
    }
    let largest = p.x0.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if largest > cfg.domain_limit {
        return Err(SimError::OutsideDomain { value: largest, limit: cfg.domain_limit });
    }
    let mode = initial_mode(p.controller, p.t0, p.x0);
    if let Some(s) = singular_at(p.controller, p.t0, p.x0, &mode)
        && !(s.value.abs() > cfg.singular_tol)
    {
        return Err(SimError::InitialSingular { surface: s.surface, value: s.value });
    }
    Ok(())
}

/// Runs `problem` to its outcome, calling `observer` at every output point
/// (every accepted step, or every `output_dt`, and at each event).
pub fn simulate(problem: &SimProblem, cfg: &SimConfig, observer: &mut dyn FnMut(&Record)) -> Result<RunSummary, SimError> {
    check_problem(problem, cfg)?;
    let (plant, controller) = (problem.plant, problem.controller);
    let n = plant.n_states();
    let m = plant.n_inputs();
    let mut stepper = make_stepper(cfg, n);
    let mut mode = initial_mode(controller, problem.t0, problem.x0);
    let mut x_cur = problem.x0.to_vec();
    // where the current mode began (the start of the law now in force)
    let mut mode_start = problem.x0.to_vec();
    let mut t_cur = problem.t0;
    let mut switch_log: Vec<Switch> = Vec::new();
    let mut max_abs_input = 0.0f64;
    let mut next_output = problem.t0;
    let mut xbuf = vec![0.0; n];
    let has_singular = singular_at(controller, t_cur, &x_cur, &mode).is_some();
    let target = controller.equilibrium().filter(|e| e.len() == n).unwrap_or_default();
    let converge_tol = cfg.converge_tol_for(distance(&x_cur, &target));
    let mut ws = EventWorkspace::new(n, n_guards(controller, &mode) + 3);
    let over_limit = |max_u: f64| cfg.input_limit.is_some_and(|l| max_u > l);

    let outcome = 'run: loop {
        // A guard already satisfied on entering a mode fires at once.
        if let Some((sw, i)) = controller.switching().and_then(|sw| {
            let mut gbuf = vec![0.0; sw.n_guards(&mode)];
            sw.guards(t_cur, &x_cur, &mode, &mut gbuf);
            (0..gbuf.len())
                .find(|&i| match sw.guard_crossing(&mode, i) {
                    Crossing::Rising => gbuf[i] > 0.0,
                    Crossing::Falling => gbuf[i] < 0.0,
                    Crossing::Either => false,
                })
                .map(|i| (sw, i))
        }) {
            let new = sw.on_guard(t_cur, &x_cur, &mode, i);
            if new != mode {
                if let Some(o) = log_switch(&mut switch_log, controller, t_cur, &mode, &new, cfg) {
                    break 'run o;
                }
                mode = new;
                mode_start.copy_from_slice(&x_cur);
                continue;
            }
        }

        let sys = ClosedLoop::new(plant, controller, mode, m);
        let guards =
            RunGuards { controller, mode, n_controller: n_guards(controller, &mode), has_singular, cfg, target: &target, converge_tol };
        let started = if t_cur == problem.t0 && switch_log.is_empty() {
            stepper.init(&sys, t_cur, &x_cur)
        } else {
            stepper.restart(&sys, t_cur, &x_cur)
        };
        if let Err(e) = started {
            break 'run failure_outcome(e);
        }
        if t_cur == problem.t0 {
            emit(&sys, observer, t_cur, &x_cur, &mut max_abs_input);
            if over_limit(max_abs_input) {
                break 'run Outcome::InputLimit;
            }
            next_output = t_cur + cfg.output_dt.unwrap_or(0.0);
            // a start already within the tolerance has converged (the monitor only sees crossings)
            if switch_log.is_empty() && converge_tol > 0.0 && distance(&x_cur, &target) <= converge_tol {
                break 'run converged_outcome(controller, t_cur, &x_cur, &mode, &mode_start);
            }
        }
        // false stops the integration (`Advance::Stopped`): the input limit is exceeded
        let mut on_step = |s: &dyn Stepper| {
            emit_step(&sys, s, cfg, &mut next_output, &mut xbuf, observer, &mut max_abs_input, s.t());
            !over_limit(max_abs_input)
        };
        let adv = advance(stepper.as_mut(), &sys, &guards, cfg.t_end, &mut ws, &mut on_step);
        match adv {
            Advance::Reached { t } => {
                t_cur = t;
                x_cur.copy_from_slice(stepper.x());
                break 'run Outcome::Horizon;
            }
            Advance::Stopped { t } => {
                t_cur = t;
                x_cur.copy_from_slice(stepper.x());
                break 'run Outcome::InputLimit;
            }
            Advance::Failed(e) => {
                t_cur = stepper.t();
                x_cur.copy_from_slice(stepper.x());
                break 'run failure_outcome(e);
            }
            Advance::Event { index, t } => {
                // Output between the last recorded point and the event.
                if cfg.output_dt.is_some() {
                    emit_step(&sys, stepper.as_ref(), cfg, &mut next_output, &mut xbuf, observer, &mut max_abs_input, t);
                }
                t_cur = t;
                x_cur.copy_from_slice(ws.event_state());
                emit(&sys, observer, t_cur, &x_cur, &mut max_abs_input);
                if over_limit(max_abs_input) {
                    break 'run Outcome::InputLimit;
                }
                let nc = guards.n_controller;
                if let Some(sw) = controller.switching().filter(|_| index < nc) {
                    let new = sw.on_guard(t, &x_cur, &mode, index);
                    if let Some(o) = log_switch(&mut switch_log, controller, t, &mode, &new, cfg) {
                        break 'run o;
                    }
                    mode = new;
                    mode_start.copy_from_slice(&x_cur);
                    continue 'run;
                }
                break 'run match index - nc {
                    MON_SINGULAR => {
                        Outcome::Singular { surface: singular_at(controller, t, &x_cur, &mode).map_or("?", |s| s.surface).to_string() }
                    }
                    MON_CONVERGED => converged_outcome(controller, t, &x_cur, &mode, &mode_start),
                    _ => Outcome::LeftDomain,
                };
            }
        }
    };
    let stats = stepper.stats();
    Ok(RunSummary {
        outcome,
        t_final: t_cur,
        switches: switch_log.len(),
        switch_log,
        final_norm: distance(&x_cur, &target),
        final_state: x_cur,
        max_abs_input,
        n_rhs: stats.n_rhs,
        n_steps: stats.n_accepted,
        n_rejected: stats.n_rejected,
    })
}

/// The verdict at the convergence monitor: `Converged`, unless the
/// controller's certificate says that the closed loop from `mode_start` (the
/// state where the current mode began: the start, for a controller that does
/// not switch) reaches the singular surface ([`nrfl_core::Certificate::singular_time`]).
/// Under the chained-form paper's (25) a start just outside W crosses $z_3 = 0$ only when
/// $\lVert x\rVert$ is already tiny, late (up to ~$10^3$ s), where the
/// integrator no longer resolves $x_5 \sim z_3^3$, and the integrated state
/// fixes the crossing only to the integration tolerance; the exact linear
/// $z$-dynamics (26) from the mode's well-resolved start decide it. The run
/// stops here either way. (A zero at $t = 0$ of the mode start is not one:
/// the equilibrium itself lies on the surface.)
pub(crate) fn converged_outcome(c: &dyn Controller, t: f64, x: &[f64], mode: &Mode, mode_start: &[f64]) -> Outcome {
    match c.certificate().and_then(|k| k.singular_time(mode_start)).filter(|dt| *dt > 0.0) {
        Some(dt) => Outcome::Singular {
            surface: format!(
                "{} (certified ahead: the closed loop reaches it {dt:.4} s after the mode's start)",
                singular_at(c, t, x, mode).map_or("the singular surface", |s| s.surface)
            ),
        },
        None => Outcome::Converged,
    }
}

pub(crate) fn failure_outcome(e: StepFailure) -> Outcome {
    match e {
        StepFailure::NonFinite { .. } => Outcome::NonFinite,
        StepFailure::TooManySteps { .. } => Outcome::StepLimit,
        other => Outcome::SolverFailure { reason: other.to_string() },
    }
}

/// Records a switch; returns the outcome if a switch limit or chattering stops the run.
fn log_switch(log: &mut Vec<Switch>, c: &dyn Controller, t: f64, from: &Mode, to: &Mode, cfg: &SimConfig) -> Option<Outcome> {
    log.push(Switch { t, from: mode_name(c, from), to: mode_name(c, to) });
    if log.len() > cfg.max_switches {
        return Some(Outcome::SwitchLimit);
    }
    let k = cfg.chatter_count;
    if k >= 2 && log.len() >= k && t - log[log.len() - k].t <= cfg.chatter_window {
        return Some(Outcome::Chattering);
    }
    None
}

pub(crate) fn emit(sys: &ClosedLoop, observer: &mut dyn FnMut(&Record), t: f64, x: &[f64], max_u: &mut f64) {
    let mut u = [0.0; MAX_INPUTS];
    sys.input(t, x, &mut u);
    let u = &u[..sys.n_inputs];
    for v in u {
        *max_u = max_u.max(v.abs());
    }
    observer(&Record { t, x, u, mode: &sys.mode });
}

#[allow(clippy::too_many_arguments)]
fn emit_step(
    sys: &ClosedLoop,
    s: &dyn Stepper,
    cfg: &SimConfig,
    next_output: &mut f64,
    xbuf: &mut [f64],
    observer: &mut dyn FnMut(&Record),
    max_u: &mut f64,
    t_until: f64,
) {
    match cfg.output_dt {
        None => emit(sys, observer, s.t(), s.x(), max_u),
        Some(dt) => {
            // Output points strictly before t_until (an event point is emitted by the caller).
            while *next_output <= t_until && *next_output <= s.t() {
                if *next_output > s.t_prev() || *next_output == s.t() {
                    s.dense(*next_output, xbuf);
                    emit(sys, observer, *next_output, xbuf, max_u);
                }
                *next_output += dt;
            }
            // Peak input is tracked at step ends too, not only at output samples.
            let mut u = [0.0; MAX_INPUTS];
            sys.input(s.t(), s.x(), &mut u);
            for v in &u[..sys.n_inputs] {
                *max_u = max_u.max(v.abs());
            }
        }
    }
}
