//! The batched run: [`LANES`] samples of a sweep integrated together by one
//! DOPRI5 or DOP853 whose every vector operation and right-hand side acts on
//! [`Batch`] lanes, each lane with its own time, step size, accept/reject
//! decision and monitors.
//!
//! The scalar run ([`simulate`]) spends its time in chains of dependent
//! divisions and cube roots (latency, not throughput); independent
//! trajectories fill those pipeline gaps and let `+ - * /` run packed. A lane
//! that finishes (converged, left the domain, singular, at the horizon, failed) is
//! refilled at once with the next pending sample, so the lanes stay busy.
//!
//! **Bit-for-bit equal to [`simulate`].** Each lane performs, operation for
//! operation, what the scalar stepper ([`Dopri5`](crate::ode::Dopri5) or
//! [`Dop853`](crate::ode::Dop853)) and the run loop perform: the start (first
//! right-hand side, Hairer's initial step, the input at $t_0$) is the scalar
//! code itself; the stages, error norm and step control repeat the scalar
//! formulas in the same order (`dopri5.rs`, `dop853.rs` here); an event is
//! located by loading the lane's step into the scalar stepper and calling the
//! same `prepare_dense` (DOP853's three lazy dense stages) and Illinois search.
//! So a sample's [`RunSummary`] does not depend on which samples share its
//! batch, and a sweep's CSV is the same with or without batching
//! (`tests/tests/batch.rs`, for both methods and every outcome).
//!
//! The lane machinery (`LaneRun`: refills, failure checks, accept/reject,
//! monitors, events) is shared; a method is a `LaneMethod` (its stages, step
//! factor, FSAL pair and scalar stepper).
//!
//! Eligible: DOPRI5 (with output sampling: the inputs at the `output_dt`
//! samples of each lane's dense output count in its peak, as in the scalar
//! run) or DOP853 without output sampling, a plant and controller that
//! offer themselves on lanes ([`nrfl_core::Plant::on_lanes`],
//! [`nrfl_core::Controller::on_lanes`]), a non-switching controller. Anything
//! else (and any sample whose start differs, e.g. in its mode) runs through
//! [`simulate`].
//!
//! **Families of models.** A sweep over a model parameter (a stiffness, a link
//! mass) gives each sample its own plant and controller. When the controllers'
//! laws are tapes of one program ([`nrfl_core::Controller::straight_line`],
//! [`nrfl_core::Tape::same_program`]: the same code traced with other
//! constants), [`simulate_family`] runs such samples together: each lane loads
//! its own tape's constants and fixed inputs into one register file
//! ([`nrfl_core::LaneFile`]), and keeps its own rest point for the convergence
//! monitor, so each lane is still its scalar run bit for bit. The plants run
//! the same way when they trace ([`nrfl_core::Plant::on_symbols`]): each
//! sample's field is traced into a tape of $(x, u)$ when its lane starts, and
//! all lanes' plant tapes run as one program; a plant that does not trace is
//! evaluated lane by lane on `f64`. On `flexjoint2-stiffness` the plant tapes
//! took the plants from ~22 % of the run (lane by lane) to a few per cent.

use std::cell::RefCell;
use std::sync::Arc;

use nrfl_core::{
    Batch, Control, Controller, Dynamics, LANES, LaneFile, Lanes, Mode, Plant, Scalar, Sym, Tape, initial_mode, n_guards, singular_at,
};

use crate::ode::events::earliest_event;
use crate::ode::{AdaptiveConfig, Direction, EventWorkspace, Guards, Stats, StepFailure, Stepper};
use crate::run::{
    ClosedLoop, MAX_INPUTS, MAX_STATES, MON_CONVERGED, MON_DOMAIN, MON_SINGULAR, Method, Outcome, RunGuards, RunSummary, SimConfig,
    SimError, SimProblem, adaptive_config, check_problem, converged_outcome, distance, emit, failure_outcome, simulate,
};

mod dop853;
mod dopri5;

/// Fewer samples than this run one at a time even when batchable: a batch
/// costs all [`LANES`] lanes per step however few are busy, and a lane costs
/// 0.25-0.7 of a scalar right-hand side (the chained kernel: 158 ns per 8 lanes
/// against 29 ns scalar, break-even at 5.5 busy lanes; the robot's compiled
/// law: 1.24 µs against 0.63 µs, break-even at 2), so batches of 1-3 gain nothing or lose.
/// A sweep that varies a plant parameter gives every sample its own model;
/// those share lanes as a family ([`simulate_family`]) when their laws run one
/// program. The rows are the same either way.
pub const MIN_BATCH: usize = LANES / 2;

/// Whether [`simulate_many`] batches this plant and controller under `cfg`
/// (otherwise it runs each sample through [`simulate`]).
pub fn batchable(plant: &dyn Plant, controller: &dyn Controller, cfg: &SimConfig) -> bool {
    lanes_eligible(plant, controller, cfg) && (controller.on_lanes().is_some() || traces(plant, controller))
}

/// How a sweep whose first samples are `first` and `second` (the next one, if
/// any) runs under `cfg`, in one line for a user: on lanes as one model or as a
/// family of models, with a closed-loop tape (its length) or lane code, or one
/// sample at a time and which capability is missing (`nrfl sweep --dry-run`).
pub fn lane_plan(first: Sample, second: Option<Sample>, cfg: &SimConfig) -> String {
    let (plant, controller) = (first.plant, first.controller);
    let alone = |why: &str| format!("one sample at a time: {why}");
    if !lanes_method(cfg) {
        return alone(&format!(
            "`sim.method = {}` has no batched path (dopri5 has; dop853 without `sim.output_dt`)",
            format!("{:?}", cfg.method).to_lowercase()
        ));
    }
    if plant.on_lanes().is_none() {
        return alone("the plant does not offer lanes (`Plant::on_lanes`: generic code that neither branches on values nor reads t)");
    }
    if controller.switching().is_some() {
        return alone("the controller switches");
    }
    if plant.n_states() > MAX_STATES || plant.n_inputs() > MAX_INPUTS {
        return alone(&format!("more than {MAX_STATES} states or {MAX_INPUTS} inputs"));
    }
    let one_model = second.is_none_or(|s| std::ptr::addr_eq(s.plant, plant) && std::ptr::addr_eq(s.controller, controller));
    let tape = ClosedTape::trace(plant, controller, first.x0).map(|c| c.tape.stats().instructions);
    let closed = |n: usize| format!("law and plant traced into one closed-loop tape of {n} instructions");
    if one_model {
        return match (tape, controller.on_lanes()) {
            (Some(n), _) => format!("on SIMD lanes, {LANES} samples at a time: one model, {}", closed(n)),
            (None, Some(_)) => format!("on SIMD lanes, {LANES} samples at a time: one model, the plant's and the controller's lane code"),
            (None, None) => alone(
                "the controller offers neither lanes (`Controller::on_lanes`) nor a law that traces with the plant (`Controller::on_symbols`)",
            ),
        };
    }
    let s = second.expect("not one model");
    if !same_family((plant, controller), (s.plant, s.controller), cfg) {
        return alone(
            "each sample has its own model, and the laws are not one family (`Controller::on_symbols` with `Plant::on_symbols`, or `Controller::straight_line` without a singular surface)",
        );
    }
    match tape {
        Some(n) => format!("on SIMD lanes, {LANES} samples at a time: a family of models, each lane its own {}", closed(n)),
        None => format!(
            "on SIMD lanes, {LANES} samples at a time: a family of models, one law tape with each lane's constants and each lane's plant on f64"
        ),
    }
}

/// Whether plant and controller offer their code on symbols, to be traced
/// into one closed-loop tape ([`ClosedTape`]; code that turns out to branch on
/// a value fails the trace, and runs unbatched).
fn traces(plant: &dyn Plant, controller: &dyn Controller) -> bool {
    plant.on_symbols().is_some() && controller.on_symbols().is_some()
}

/// What both batched paths need: a method with a lanes path, a plant that
/// offers lanes (generic, branch-free, time-invariant dynamics), a controller
/// that does not switch, and dimensions within the lanes' buffers.
fn lanes_eligible(plant: &dyn Plant, controller: &dyn Controller, cfg: &SimConfig) -> bool {
    lanes_method(cfg)
        && plant.on_lanes().is_some()
        && controller.switching().is_none()
        && plant.n_states() <= MAX_STATES
        && plant.n_inputs() <= MAX_INPUTS
}

/// Whether the method and output settings have a batched path: DOPRI5, and
/// DOP853 without `output_dt` (with it the scalar DOP853 computes its three
/// dense stages at every step, which the lanes do not).
fn lanes_method(cfg: &SimConfig) -> bool {
    match cfg.method {
        Method::Dopri5 => true,
        Method::Dop853 => cfg.output_dt.is_none(),
        _ => false,
    }
}

/// Runs every initial state in `x0s` from `t0` to its outcome, as
/// [`check_problem`] followed by [`simulate`] would (same results, bit for
/// bit), batching [`LANES`] samples at a time when [`batchable`].
pub fn simulate_many(
    plant: &dyn Plant,
    controller: &dyn Controller,
    x0s: &[Vec<f64>],
    t0: f64,
    cfg: &SimConfig,
) -> Vec<Result<RunSummary, SimError>> {
    let samples: Vec<Sample> = x0s.iter().map(|x0| Sample { plant, controller, x0 }).collect();
    let feed = InOrder::new(samples.len());
    run_model(&samples, t0, cfg, &feed);
    feed.results()
}

/// The samples of one model (`samples[0]`'s plant and controller for all) that
/// `feed` hands out, on this thread's lanes where [`batchable`], else one at a time.
fn run_model(samples: &[Sample], t0: f64, cfg: &SimConfig, feed: &dyn Feed) {
    let Some(first) = samples.first() else { return };
    let (plant, controller) = (first.plant, first.controller);
    if !batchable(plant, controller, cfg) || cfg.validate().is_err() || samples.len() < MIN_BATCH {
        return run_alone(samples, t0, cfg, feed);
    }
    // One closed-loop tape for every lane when the law is one and the plant traces
    // (a singular surface is monitored as on `Shared` lanes, below).
    if let Some(closed) = ClosedTape::trace(plant, controller, first.x0) {
        let tape = Arc::new(closed.tape);
        let mut file = LaneFile::new(tape.clone(), closed.fixed.len());
        for l in 0..LANES {
            let loaded = file.load_lane(l, &tape, closed.fixed);
            debug_assert!(loaded, "a tape runs its own program");
        }
        let file = RefCell::new(file);
        return run_batch(LaneEval::Closed { file: &file, per_sample: false }, samples, t0, cfg, feed);
    }
    let (Some(lane_plant), Some(lane_control)) = (plant.on_lanes(), controller.on_lanes()) else {
        return run_alone(samples, t0, cfg, feed);
    };
    run_batch(LaneEval::Shared { plant: lane_plant, control: lane_control }, samples, t0, cfg, feed)
}

/// Every sample `feed` hands out, one at a time.
fn run_alone(samples: &[Sample], t0: f64, cfg: &SimConfig, feed: &dyn Feed) {
    while let Some(i) = feed.next() {
        feed.done(i, samples[i].run_alone(t0, cfg));
    }
}

/// Where a batched run takes its samples (indices into its slice) and leaves
/// their results: each sample is handed out once, to one run.
pub trait Feed {
    /// The next sample to start, if any is left.
    fn next(&self) -> Option<usize>;
    /// Sample `i`'s result.
    fn done(&self, i: usize, result: Result<RunSummary, SimError>);
}

/// One run's own samples, in order.
struct InOrder {
    next: std::cell::Cell<usize>,
    results: RefCell<Vec<Option<Result<RunSummary, SimError>>>>,
}

impl InOrder {
    fn new(n: usize) -> Self {
        InOrder { next: std::cell::Cell::new(0), results: RefCell::new((0..n).map(|_| None).collect()) }
    }
    fn results(self) -> Vec<Result<RunSummary, SimError>> {
        self.results.into_inner().into_iter().map(|r| r.expect("every sample is run exactly once")).collect()
    }
}

impl Feed for InOrder {
    fn next(&self) -> Option<usize> {
        let i = self.next.get();
        (i < self.results.borrow().len()).then(|| {
            self.next.set(i + 1);
            i
        })
    }
    fn done(&self, i: usize, result: Result<RunSummary, SimError>) {
        self.results.borrow_mut()[i] = Some(result);
    }
}

/// Samples shared by several threads' runs (a sweep's chunk of one model or
/// one family): each run takes the next untaken sample when a lane falls idle,
/// so the threads finish within about one trajectory of each other and each
/// drains its lanes once per chunk (lanes drained at the end of every fixed
/// task cost 10 % of a one-thread robot sweep). `stop` ends the handing out
/// early (a cancelled sweep).
pub struct SharedFeed<'a> {
    next: std::sync::atomic::AtomicUsize,
    results: Vec<std::sync::OnceLock<Result<RunSummary, SimError>>>,
    stop: &'a (dyn Fn() -> bool + Sync),
}

impl<'a> SharedFeed<'a> {
    pub fn new(n: usize, stop: &'a (dyn Fn() -> bool + Sync)) -> Self {
        SharedFeed { next: std::sync::atomic::AtomicUsize::new(0), results: (0..n).map(|_| std::sync::OnceLock::new()).collect(), stop }
    }
    /// Every sample's result, `None` for samples never handed out (after `stop`).
    pub fn results(self) -> Vec<Option<Result<RunSummary, SimError>>> {
        self.results.into_iter().map(|r| r.into_inner()).collect()
    }
}

impl Feed for SharedFeed<'_> {
    fn next(&self) -> Option<usize> {
        if (self.stop)() {
            return None;
        }
        let i = self.next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        (i < self.results.len()).then_some(i)
    }
    fn done(&self, i: usize, result: Result<RunSummary, SimError>) {
        let set = self.results[i].set(result);
        debug_assert!(set.is_ok(), "sample {i} handed out twice");
    }
}

/// How the samples of a [`SharedFeed`] relate: all of one model (only their
/// starts differ), or of one family of models ([`same_family`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kinship {
    OneModel,
    Family,
}

/// One thread's share of `samples` (all of one model or all of one family, as
/// `kinship` says: the caller checks), taken from `feed` until it is empty,
/// on this thread's lanes; every thread of a sweep's pool runs this with the
/// same `feed`. Each sample's result is its scalar run's, bit for bit.
pub fn simulate_shared(samples: &[Sample], kinship: Kinship, t0: f64, cfg: &SimConfig, feed: &SharedFeed) {
    match kinship {
        Kinship::OneModel => run_model(samples, t0, cfg, feed),
        Kinship::Family => run_family(samples, t0, cfg, feed),
    }
}

/// The closed loop as one tape: inputs $[x, \text{fixed}]$ (the law's fixed
/// inputs), outputs $[u, \dot x]$ with $u$ the controller's law and $\dot x$
/// the plant's field on it ([`Plant::on_symbols`]), traced together so that
/// what both compute (on the robots: $\sin$ and $\cos$ of the link angles,
/// the link inertia, the bias forces that the torque cancels) is computed
/// once. The law is the controller's generic code where it offers it
/// ([`Controller::on_symbols`]; no fixed inputs), else its tape
/// ([`Controller::straight_line`]) replayed. Either way the same operations
/// as the controller's `f64` law followed by the plant's `f64` code, so each
/// lane is still the scalar run bit for bit.
struct ClosedTape<'c> {
    tape: Tape,
    fixed: &'c [f64],
}

impl<'c> ClosedTape<'c> {
    fn trace(plant: &dyn Plant, controller: &'c dyn Controller, x0: &[f64]) -> Option<Self> {
        let f = plant.on_symbols()?;
        let (n, m) = (plant.n_states(), plant.n_inputs());
        if x0.len() != n || controller.n_inputs() != m {
            return None;
        }
        if let Some(law) = controller.on_symbols() {
            let tape = nrfl_core::trace::trace(x0, |s| {
                let mut out = vec![Sym::cst(f64::NAN); m + n];
                let (u, dx) = out.split_at_mut(m);
                law.control(f64::NAN, s, &Mode::default(), u);
                f.xdot(f64::NAN, s, u, dx);
                out
            });
            return tape.ok().map(|tape| ClosedTape { tape, fixed: &[] });
        }
        let law = controller.straight_line()?;
        if law.tape.n_inputs() != n + law.fixed.len() || law.tape.n_outputs() != m {
            return None;
        }
        let inputs: Vec<f64> = x0.iter().chain(law.fixed).copied().collect();
        let tape = nrfl_core::trace::trace(&inputs, |s| {
            let mut out = vec![Sym::cst(f64::NAN); m + n];
            let (u, dx) = out.split_at_mut(m);
            if law.tape.eval(s, u, &mut nrfl_core::Scratch::new()).is_ok() {
                f.xdot(f64::NAN, &s[..n], u, dx);
            }
            out
        });
        tape.ok().map(|tape| ClosedTape { tape, fixed: law.fixed })
    }
}

/// One sample of a batch: its own plant and controller (the same for every
/// sample of a [`simulate_many`]; each sample's own in a [`simulate_family`]).
#[derive(Clone, Copy)]
pub struct Sample<'a> {
    pub plant: &'a dyn Plant,
    pub controller: &'a dyn Controller,
    pub x0: &'a [f64],
}

impl Sample<'_> {
    /// The sample through the scalar run, as `nrfl sweep` runs it unbatched.
    fn run_alone(&self, t0: f64, cfg: &SimConfig) -> Result<RunSummary, SimError> {
        simulate_one(self.plant, self.controller, self.x0, t0, cfg)
    }
}

/// Whether two samples' models can share the lanes of one [`simulate_family`]
/// run under `cfg`: neither controller switches, both plants offer lanes (the
/// promise of time-invariant dynamics) with the same dimensions, and either
/// both laws and plants offer themselves on symbols (then each lane traces its
/// own closed loop, a lane whose program differs runs alone, and a singular
/// surface is monitored lane by lane on `f64`) or both controllers are
/// straight-line programs ([`Controller::straight_line`]) running the same
/// program with as many fixed inputs and without a singular surface (each
/// lane's plant then on `f64`).
pub fn same_family(a: (&dyn Plant, &dyn Controller), b: (&dyn Plant, &dyn Controller), cfg: &SimConfig) -> bool {
    let lanes = |p: &dyn Plant, c: &dyn Controller| lanes_eligible(p, c, cfg);
    if !(lanes(a.0, a.1) && lanes(b.0, b.1) && a.0.n_states() == b.0.n_states() && a.0.n_inputs() == b.0.n_inputs()) {
        return false;
    }
    // Laws traced with their plants: the programs are compared when each lane
    // loads its closed-loop tape (a sample whose program differs runs alone),
    // so grouping needs no tape of the law alone; singular surfaces are
    // monitored lane by lane with each lane's own controller.
    if traces(a.0, a.1) && traces(b.0, b.1) {
        return true;
    }
    if a.1.singular_surface().is_some() || b.1.singular_surface().is_some() {
        return false;
    }
    let (Some(la), Some(lb)) = (a.1.straight_line(), b.1.straight_line()) else { return false };
    la.fixed.len() == lb.fixed.len() && la.tape.same_program(lb.tape)
}

/// Runs samples of different models (a parameter sweep: each sample its own
/// plant and controller) together on lanes, as [`simulate`] runs each alone
/// (same results, bit for bit): each lane evaluates its own controller's tape
/// and its own plant (as a tape too when the plants trace), all lanes' tapes
/// in one run of their shared program ([`LaneFile`]). Samples outside the first one's family
/// ([`same_family`]) run alone.
pub fn simulate_family(samples: &[Sample], t0: f64, cfg: &SimConfig) -> Vec<Result<RunSummary, SimError>> {
    let feed = InOrder::new(samples.len());
    run_family(samples, t0, cfg, &feed);
    feed.results()
}

/// The samples of one family (`samples[0]`'s, [`same_family`]) that `feed`
/// hands out, on this thread's lanes (samples outside it, one at a time).
fn run_family(samples: &[Sample], t0: f64, cfg: &SimConfig, feed: &dyn Feed) {
    let Some(&first) = samples.first().filter(|f| same_family((f.plant, f.controller), (f.plant, f.controller), cfg)) else {
        return run_alone(samples, t0, cfg, feed);
    };
    if cfg.validate().is_err() || samples.len() < MIN_BATCH {
        return run_alone(samples, t0, cfg, feed);
    }
    // Law and plant in one tape per sample when the plants trace (else each lane's plant on `f64`).
    if let Some(closed) = ClosedTape::trace(first.plant, first.controller, first.x0) {
        let file = RefCell::new(LaneFile::new(Arc::new(closed.tape), closed.fixed.len()));
        return run_batch(LaneEval::Closed { file: &file, per_sample: true }, samples, t0, cfg, feed);
    }
    // (the law's tape with each lane's plant on `f64`: no singular surfaces, `same_family`)
    let Some(law) = first.controller.straight_line().filter(|_| first.controller.singular_surface().is_none()) else {
        return run_alone(samples, t0, cfg, feed);
    };
    let file = RefCell::new(LaneFile::new(law.tape.clone(), law.fixed.len()));
    run_batch(LaneEval::Family { file: &file, plants: [first.plant; LANES] }, samples, t0, cfg, feed)
}

/// The lanes' integrator loop is compiled twice, the second time for AVX2,
/// picked at run time ([`nrfl_core::has_avx2`]): the loop, its rounds, stages
/// and monitors are `#[inline(always)]` into both.
fn run_batch(eval: LaneEval, samples: &[Sample], t0: f64, cfg: &SimConfig, feed: &dyn Feed) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn wide(eval: LaneEval, samples: &[Sample], t0: f64, cfg: &SimConfig, feed: &dyn Feed) {
            run_method(eval, samples, t0, cfg, feed)
        }
        if nrfl_core::has_avx2() {
            // SAFETY: the CPU has AVX2.
            return unsafe { wide(eval, samples, t0, cfg, feed) };
        }
    }
    run_method(eval, samples, t0, cfg, feed)
}

#[inline(always)]
fn run_method(eval: LaneEval, samples: &[Sample], t0: f64, cfg: &SimConfig, feed: &dyn Feed) {
    match cfg.method {
        Method::Dop853 => run_lanes::<dop853::Dop853Lanes>(eval, samples, t0, cfg, feed),
        _ => run_lanes::<dopri5::Dopri5Lanes>(eval, samples, t0, cfg, feed),
    }
}

/// One sample through the scalar run, as `nrfl sweep` runs it unbatched.
fn simulate_one(plant: &dyn Plant, controller: &dyn Controller, x0: &[f64], t0: f64, cfg: &SimConfig) -> Result<RunSummary, SimError> {
    let p = SimProblem { plant, controller, x0, t0 };
    check_problem(&p, cfg).and_then(|_| simulate(&p, cfg, &mut |_| {}))
}

/// The batched loop for method `M`: lanes take samples from `feed` until it is empty.
#[inline(always)]
fn run_lanes<M: LaneMethod>(eval: LaneEval, samples: &[Sample], t0: f64, cfg: &SimConfig, feed: &dyn Feed) {
    let mut batch = LaneRun::<M>::new(samples[0].plant, eval, cfg);
    let mut empty = false;
    loop {
        // Refill idle lanes; samples that cannot start in a lane finish here.
        for l in 0..LANES {
            while batch.sample[l].is_none() && !empty {
                let Some(i) = feed.next() else {
                    empty = true;
                    break;
                };
                match batch.start(l, i, &samples[i], t0) {
                    Start::Lane => {}
                    Start::Done(r) => feed.done(i, r),
                    Start::Scalar => feed.done(i, samples[i].run_alone(t0, cfg)),
                }
            }
        }
        if batch.sample.iter().all(Option::is_none) {
            break;
        }
        for (i, r) in batch.round() {
            feed.done(i, Ok(r));
        }
    }
}

/// What the lanes evaluate: one model on all lanes (its plant and controller
/// on [`Batch`]), or a family: the lanes' law tapes, each with its own
/// constants, in one run of their program, and the lanes' plants.
#[derive(Clone, Copy)]
enum LaneEval<'a> {
    Shared {
        plant: &'a dyn Dynamics<Batch>,
        control: &'a dyn Control<Batch>,
    },
    Family {
        file: &'a RefCell<LaneFile>,
        plants: [&'a dyn Plant; LANES],
    },
    /// Law and plant as one tape ([`ClosedTape`]), outputs $[u, \dot x]$: one
    /// model's on every lane, or (`per_sample`) each sample's own, traced
    /// when its lane starts (a sample whose tape runs another program runs alone).
    Closed {
        file: &'a RefCell<LaneFile>,
        per_sample: bool,
    },
}

/// The lane right-hand side: the controller and the plant on all lanes at once.
struct LaneRhs<'a> {
    eval: LaneEval<'a>,
    mode: Mode,
    m: usize,
}

impl LaneRhs<'_> {
    #[inline(always)]
    fn eval(&self, x: &[Batch], dx: &mut [Batch], u: &mut [Batch; MAX_INPUTS]) {
        match self.eval {
            LaneEval::Shared { plant, control } => {
                // Lanes are at different times; batchable models do not read t.
                control.control(f64::NAN, x, &self.mode, &mut u[..self.m]);
                plant.xdot(f64::NAN, x, &u[..self.m], dx);
            }
            LaneEval::Closed { file, .. } => {
                file.borrow_mut().eval_split(x, &mut u[..self.m], dx);
            }
            LaneEval::Family { file, plants } => {
                file.borrow_mut().eval(x, &mut u[..self.m]);
                let n = x.len();
                // each lane's own plant, on f64 (time-invariant: t is NaN as above)
                let (mut xl, mut ul, mut dl) = ([0.0; MAX_STATES], [0.0; MAX_INPUTS], [0.0; MAX_STATES]);
                for (l, plant) in plants.iter().enumerate() {
                    for j in 0..n {
                        xl[j] = x[j].0[l];
                    }
                    for k in 0..self.m {
                        ul[k] = u[k].0[l];
                    }
                    Dynamics::<f64>::xdot(*plant, f64::NAN, &xl[..n], &ul[..self.m], &mut dl[..n]);
                    for j in 0..n {
                        dx[j].0[l] = dl[j];
                    }
                }
            }
        }
    }
}

/// A scalar stepper's state right after a successful `init`.
struct ScalarStart<'s> {
    t: f64,
    t_prev: f64,
    h: f64,
    err_prev: f64,
    stats: Stats,
    x: &'s [f64],
    k1: &'s [f64],
}

/// What [`LaneRun`] needs of a method: its stages on lanes (repeating the
/// scalar stepper's `attempt` operation for operation), its step-factor
/// formula, its FSAL pair, and the scalar stepper it mirrors (for starts and
/// for event location on a lane's dense output).
trait LaneMethod {
    type Scalar: Stepper;
    /// The floor of the error memory (`facold`).
    const ERR_PREV_INIT: f64;
    /// Lane stage buffers for dimension `n`.
    fn new(n: usize) -> Self;
    /// The scalar stepper configured as `make_stepper` configures it.
    fn scalar(n: usize, ac: AdaptiveConfig) -> Self::Scalar;
    fn scalar_stats(s: &mut Self::Scalar) -> &mut Stats;
    fn scalar_start(s: &Self::Scalar) -> ScalarStart<'_>;
    /// `f` at the lanes' current points (the first stage).
    fn k1(&mut self) -> &mut [Batch];
    /// One attempt with per-lane lengths `h` (idle lanes: h = 0): fills the
    /// stages and `x_new`, leaves the input of the stage at the step end in
    /// `u_end`; returns each lane's error norm as the scalar `step` sees it
    /// (non-finite: +inf) and the rhs calls the scalar step counts for it.
    #[allow(clippy::too_many_arguments)]
    fn attempt(
        &mut self,
        f: &LaneRhs,
        ac: &AdaptiveConfig,
        x: &[Batch],
        x_new: &mut [Batch],
        y: &mut [Batch],
        h: Batch,
        u_end: &mut [Batch; MAX_INPUTS],
    ) -> ([f64; LANES], [u64; LANES]);
    /// The exponent of the step factor, `err^(-exponent)`.
    fn exponent(beta: f64) -> f64;
    /// The step factor after an accepted attempt, before clamping.
    fn accept_factor(ac: &AdaptiveConfig, err: f64, err_prev: f64, exponent: f64) -> f64;
    /// (k1, the stage at the step end): swapped in accepted lanes (FSAL).
    fn fsal(&mut self) -> (&mut [Batch], &mut [Batch]);
    /// Loads lane `l`'s last accepted step (and its counters) into the scalar
    /// stepper, so its `prepare_dense`, `dense` and `stats` are the scalar run's.
    fn load(&self, s: &mut Self::Scalar, l: usize, st: &LaneState, x: &[Batch], x_prev: &[Batch]);
}

enum Start {
    /// Running in its lane.
    Lane,
    /// Finished before the first step (bad input, or a failed start).
    Done(Result<RunSummary, SimError>),
    /// Not batchable (its start mode differs from the batch's): run alone.
    Scalar,
}

/// One lane's scalar bookkeeping (everything `Dopri5::step` and the run loop keep).
#[derive(Clone, Copy, Default)]
struct LaneState {
    t: f64,
    t_prev: f64,
    /// Step proposal.
    h: f64,
    h_done: f64,
    err_prev: f64,
    steps_since_init: usize,
    stats: Stats,
    /// Within the current step: a rejected attempt happened / it was non-finite.
    rejected: bool,
    last_nonfinite: bool,
    /// The attempt of this round: its length and end, and whether it was cut to `t_end`.
    h_try: f64,
    t_new: f64,
    truncated: bool,
    max_u: f64,
    has_singular: bool,
    /// This run's convergence tolerance (it scales with the start).
    converge_tol: f64,
    /// The next `output_dt` sample (its input counts in the peak, as in the scalar run).
    next_output: f64,
    g_start: [f64; 3],
}

/// A busy lane's model: its sample's plant and controller and the controller's rest point.
struct LaneModel<'a> {
    plant: &'a dyn Plant,
    controller: &'a dyn Controller,
    target: Vec<f64>,
    /// This sample's closed-loop tape (per-sample closed lanes), for its scalar steps.
    closed: Option<ClosedTape<'a>>,
}

impl<'a> LaneModel<'a> {
    /// The scalar closed loop in `mode`, by the lane's tape where it has one.
    fn closed_loop(&self, mode: Mode, m: usize) -> ClosedLoop<'_> {
        let sys = ClosedLoop::new(self.plant, self.controller, mode, m);
        match &self.closed {
            Some(c) => sys.with_tape(&c.tape, c.fixed),
            None => sys,
        }
    }
}

struct LaneRun<'a, M: LaneMethod> {
    eval: LaneEval<'a>,
    /// Each busy lane's model (idle: the last one it ran).
    models: [Option<LaneModel<'a>>; LANES],
    cfg: &'a SimConfig,
    ac: AdaptiveConfig,
    n: usize,
    m: usize,
    /// The mode every lane runs in (the first sample's start mode).
    mode: Option<Mode>,
    /// Sample index in each lane (`None`: idle).
    sample: [Option<usize>; LANES],
    /// Each lane's initial state (the mode's start: lanes do not switch).
    start: [[f64; MAX_STATES]; LANES],
    lane: [LaneState; LANES],
    x: Vec<Batch>,
    x_prev: Vec<Batch>,
    x_new: Vec<Batch>,
    y: Vec<Batch>,
    /// The method's stages.
    method: M,
    /// Input of the last stage (at the step end): the peak-input record.
    u_end: [Batch; MAX_INPUTS],
    /// A scalar stepper for starts and event location.
    scalar: M::Scalar,
    ws: EventWorkspace,
}

impl<'a, M: LaneMethod> LaneRun<'a, M> {
    /// `plant`: the first sample's (every sample's dimensions).
    fn new(plant: &'a dyn Plant, eval: LaneEval<'a>, cfg: &'a SimConfig) -> Self {
        let n = plant.n_states();
        let ac = adaptive_config(cfg);
        let zeros = || vec![Batch::splat(0.0); n];
        LaneRun {
            eval,
            models: std::array::from_fn(|_| None),
            cfg,
            ac,
            n,
            m: plant.n_inputs(),
            mode: None,
            sample: [None; LANES],
            start: [[0.0; MAX_STATES]; LANES],
            lane: [LaneState::default(); LANES],
            x: zeros(),
            x_prev: zeros(),
            x_new: zeros(),
            y: zeros(),
            method: M::new(n),
            u_end: [Batch::splat(0.0); MAX_INPUTS],
            scalar: M::scalar(n, ac),
            ws: EventWorkspace::new(n, 3),
        }
    }

    /// Whether a peak input `max_u` exceeds `sim.input_limit` (as [`simulate`] decides).
    fn over_limit(&self, max_u: f64) -> bool {
        self.cfg.input_limit.is_some_and(|l| max_u > l)
    }

    /// Starts sample `i` in lane `l` exactly as [`simulate`] starts it.
    fn start(&mut self, l: usize, i: usize, sample: &Sample<'a>, t0: f64) -> Start {
        let (plant, controller, x0) = (sample.plant, sample.controller, sample.x0);
        let p = SimProblem { plant, controller, x0, t0 };
        if let Err(e) = check_problem(&p, self.cfg) {
            return Start::Done(Err(e));
        }
        let mode = initial_mode(controller, t0, x0);
        if n_guards(controller, &mode) != 0 || self.mode.is_some_and(|m| m != mode) {
            return Start::Scalar;
        }
        if let LaneEval::Family { file, mut plants } = self.eval {
            // this lane's constants and fixed inputs (a sample outside the family runs alone)
            let loaded = controller.straight_line().is_some_and(|law| file.borrow_mut().load_lane(l, law.tape, law.fixed));
            if !loaded || plant.n_states() != self.n || plant.n_inputs() != self.m {
                return Start::Scalar;
            }
            plants[l] = plant;
            self.eval = LaneEval::Family { file, plants };
        }
        let mut closed = None;
        if let LaneEval::Closed { file, per_sample: true } = self.eval {
            // this sample's law and plant, traced; its constants and fixed inputs into lane l
            closed = ClosedTape::trace(plant, controller, x0).filter(|c| file.borrow_mut().load_lane(l, &c.tape, c.fixed));
            if closed.is_none() || plant.n_states() != self.n || plant.n_inputs() != self.m {
                return Start::Scalar;
            }
        }
        self.mode = Some(mode);
        let target = controller.equilibrium().filter(|e| e.len() == self.n).unwrap_or_default();
        let has_singular = singular_at(controller, t0, x0, &mode).is_some();
        let converge_tol = self.cfg.converge_tol_for(distance(x0, &target));
        self.models[l] = Some(LaneModel { plant, controller, target, closed });
        let model = self.models[l].as_ref().expect("just set");
        let sys = model.closed_loop(mode, self.m);
        // A fresh stepper's counters (Stats survive `init`).
        *M::scalar_stats(&mut self.scalar) = Stats::default();
        if let Err(e) = self.scalar.init(&sys, t0, x0) {
            let stats = self.scalar.stats();
            return Start::Done(Ok(self.summary(l, failure_outcome(e), t0, x0.to_vec(), 0.0, stats)));
        }
        let mut max_u = 0.0f64;
        emit(&sys, &mut |_| {}, t0, x0, &mut max_u);
        // as `simulate`: the input limit at the start, before the convergence check
        if self.over_limit(max_u) {
            return Start::Done(Ok(self.summary(l, Outcome::InputLimit, t0, x0.to_vec(), max_u, self.scalar.stats())));
        }
        let target = &self.models[l].as_ref().expect("just set").target;
        if converge_tol > 0.0 && distance(x0, target) <= converge_tol {
            let outcome = converged_outcome(controller, t0, x0, &mode, x0);
            return Start::Done(Ok(self.summary(l, outcome, t0, x0.to_vec(), max_u, self.scalar.stats())));
        }
        let mut g_start = [0.0; 3];
        RunGuards { controller, mode, n_controller: 0, has_singular, cfg: self.cfg, target, converge_tol }.eval(t0, x0, &mut g_start);
        let s = M::scalar_start(&self.scalar);
        let k1 = self.method.k1();
        for j in 0..self.n {
            self.x[j].0[l] = s.x[j];
            k1[j].0[l] = s.k1[j];
        }
        self.lane[l] = LaneState {
            t: s.t,
            t_prev: s.t_prev,
            h: s.h,
            h_done: 0.0,
            err_prev: s.err_prev,
            steps_since_init: 0,
            stats: s.stats,
            rejected: false,
            last_nonfinite: false,
            h_try: 0.0,
            t_new: s.t,
            truncated: false,
            max_u,
            has_singular,
            converge_tol,
            next_output: t0 + self.cfg.output_dt.unwrap_or(0.0),
            g_start,
        };
        self.sample[l] = Some(i);
        self.start[l][..x0.len()].copy_from_slice(x0);
        Start::Lane
    }

    /// Lane `l`'s model (set by `start` before any use).
    fn model(&self, l: usize) -> &LaneModel<'a> {
        self.models[l].as_ref().expect("a lane's model is set when its sample starts")
    }

    fn summary(&self, l: usize, outcome: Outcome, t: f64, x: Vec<f64>, max_u: f64, stats: Stats) -> RunSummary {
        RunSummary {
            outcome,
            t_final: t,
            switches: 0,
            switch_log: Vec::new(),
            final_norm: distance(&x, &self.model(l).target),
            final_state: x,
            max_abs_input: max_u,
            n_rhs: stats.n_rhs,
            n_steps: stats.n_accepted,
            n_rejected: stats.n_rejected,
        }
    }

    fn lane_x(&self, v: &[Batch], l: usize) -> [f64; MAX_STATES] {
        let mut out = [0.0; MAX_STATES];
        for (o, b) in out.iter_mut().zip(v) {
            *o = b.0[l];
        }
        out
    }

    fn lane_rhs(&self) -> LaneRhs<'a> {
        LaneRhs { eval: self.eval, mode: self.mode.unwrap_or_default(), m: self.m }
    }

    /// One attempt in every busy lane, then each lane's accept/reject, monitors
    /// and end of run. Returns the samples that finished.
    #[inline(always)]
    fn round(&mut self) -> Vec<(usize, RunSummary)> {
        let mut done = Vec::new();
        let (cfg, t_end) = (self.ac, self.cfg.t_end);
        // Failure checks and the attempt's length, as at the top of the scalar step's loop.
        let mut h = [0.0; LANES];
        for l in 0..LANES {
            if self.sample[l].is_none() {
                continue;
            }
            let st = &mut self.lane[l];
            let failure = if st.steps_since_init >= cfg.max_steps {
                Some(StepFailure::TooManySteps { t: st.t })
            } else if st.h.is_nan() || st.h < cfg.h_floor(st.t) {
                Some(if st.last_nonfinite {
                    StepFailure::NonFinite { t: st.t }
                } else {
                    StepFailure::StepSizeUnderflow { t: st.t, h: st.h }
                })
            } else {
                None
            };
            if let Some(f) = failure {
                let (t, stats, max_u) = (st.t, st.stats, st.max_u);
                let x = self.lane_x(&self.x, l)[..self.n].to_vec();
                let i = self.sample[l].take().expect("busy lane");
                done.push((i, self.summary(l, failure_outcome(f), t, x, max_u, stats)));
                continue;
            }
            st.truncated = st.t + 1.01 * st.h >= t_end;
            (st.h_try, st.t_new) = if st.truncated { (t_end - st.t, t_end) } else { (st.h, st.t + st.h) };
            h[l] = st.h_try;
        }
        if self.sample.iter().all(Option::is_none) {
            return done;
        }
        let f = self.lane_rhs();
        let (err, n_rhs) = self.method.attempt(&f, &self.ac, &self.x, &mut self.x_new, &mut self.y, Lanes(h), &mut self.u_end);
        let exponent = M::exponent(cfg.beta);
        let mut accepted = [false; LANES];
        for l in 0..LANES {
            if self.sample[l].is_none() {
                continue;
            }
            let st = &mut self.lane[l];
            st.stats.n_rhs += n_rhs[l];
            st.steps_since_init += 1;
            let (err, h) = (err[l], st.h_try);
            if err <= 1.0 {
                let mut fac = M::accept_factor(&cfg, err, st.err_prev, exponent);
                fac = fac.clamp(cfg.fac_min, cfg.fac_max);
                st.err_prev = err.max(M::ERR_PREV_INIT);
                if st.rejected {
                    fac = fac.min(1.0);
                }
                let mut h_next = h * fac;
                if st.truncated {
                    h_next = h_next.max(st.h);
                }
                st.h = h_next.min(cfg.h_max);
                st.h_done = h;
                st.t_prev = st.t;
                st.t = st.t_new;
                st.stats.n_accepted += 1;
                st.rejected = false;
                st.last_nonfinite = false;
                accepted[l] = true;
            } else {
                st.stats.n_rejected += 1;
                st.rejected = true;
                st.last_nonfinite = !err.is_finite();
                let fac = if err.is_finite() { (cfg.safety * err.powf(-exponent)).max(cfg.fac_min) } else { cfg.fac_min };
                st.h = h * fac;
            }
        }
        if accepted.iter().any(|&a| a) {
            // Accepted lanes move on: x_prev <- x <- x_new, and (FSAL) f at the
            // new point becomes k1 while the old k1 moves to the last stage
            // for the dense output. Lane-wise selects, so the copies vectorize.
            let (k1, k7) = self.method.fsal();
            for j in 0..self.n {
                let (x, x_new, x_prev) = (&mut self.x[j].0, &self.x_new[j].0, &mut self.x_prev[j].0);
                let (f1, f7) = (&mut k1[j].0, &mut k7[j].0);
                for l in 0..LANES {
                    let acc = accepted[l];
                    let (xo, fo) = (x[l], f1[l]);
                    x_prev[l] = if acc { xo } else { x_prev[l] };
                    x[l] = if acc { x_new[l] } else { xo };
                    f1[l] = if acc { f7[l] } else { fo };
                    f7[l] = if acc { fo } else { f7[l] };
                }
            }
            // The singular-surface monitor for all lanes at once, where the controller offers it.
            let mode = self.mode.unwrap_or_default();
            let monitors = match self.eval {
                // one model: its singular surface on lanes where the controller
                // offers it, else (`None`) every lane's monitors on `f64`
                LaneEval::Shared { .. } | LaneEval::Closed { per_sample: false, .. } => {
                    let first = self.models.iter().flatten().next().map(|m| m.controller);
                    match first.and_then(|c| c.singular_surface()) {
                        Some(s) => s.singular_lanes(&self.x, &mode).map(|s| self.monitors(s)),
                        None if matches!(self.eval, LaneEval::Closed { .. }) => Some(self.monitors(Batch::splat(f64::NAN))),
                        None => None,
                    }
                }
                // each lane's own singular surface on `f64` (`None`) where a busy lane has one
                LaneEval::Closed { per_sample: true, .. } if (0..LANES).any(|l| self.sample[l].is_some() && self.lane[l].has_singular) => {
                    None
                }
                // a `Family` has no singular surfaces (`same_family`)
                LaneEval::Family { .. } | LaneEval::Closed { per_sample: true, .. } => Some(self.monitors(Batch::splat(f64::NAN))),
            };
            for l in (0..LANES).filter(|&l| accepted[l]) {
                if let Some(r) = self.after_step(l, monitors.map(|g| g[l])) {
                    let i = self.sample[l].take().expect("busy lane");
                    done.push((i, r));
                }
            }
        }
        done
    }

    /// After an accepted step in lane `l`: the monitors of the run loop
    /// (singular surface, convergence, domain), the peak input, the end of the
    /// horizon. Returns the lane's summary if its run ended.
    /// The run loop's three monitors ([`RunGuards::eval_monitors`]: singular
    /// surface, convergence, domain) at every lane's state, given the
    /// controller's singular values there: the same operations lane-wise.
    #[inline(always)]
    fn monitors(&self, singular: Batch) -> [[f64; 3]; LANES] {
        let cfg = self.cfg;
        // each lane's rest point (x - 0.0 is x, bit for bit, as `distance` without a target)
        let target =
            |i: usize| Lanes(std::array::from_fn(|l| self.models[l].as_ref().and_then(|m| m.target.get(i)).copied().unwrap_or(0.0)));
        let mut dist2 = Batch::splat(0.0);
        let mut max_abs = [0.0f64; LANES];
        for (i, xi) in self.x.iter().enumerate() {
            let d = *xi - target(i);
            dist2 += d * d;
            for (m, v) in max_abs.iter_mut().zip(xi.0) {
                *m = m.max(v.abs());
            }
        }
        let dist = dist2.sqrt();
        std::array::from_fn(|l| {
            let mut g = [1.0; 3];
            if self.lane[l].has_singular {
                g[MON_SINGULAR] = singular.0[l].abs() - cfg.singular_tol;
            }
            if self.lane[l].converge_tol > 0.0 {
                g[MON_CONVERGED] = dist.0[l] - self.lane[l].converge_tol;
            }
            g[MON_DOMAIN] = cfg.domain_limit - max_abs[l];
            g
        })
    }

    /// `monitors`: this lane's monitor values, when computed for all lanes
    /// (the controller offers [`Controller::singular_lanes`]).
    fn after_step(&mut self, l: usize, monitors: Option<[f64; 3]>) -> Option<RunSummary> {
        let n = self.n;
        let st = &self.lane[l];
        let model = self.models[l].as_ref().expect("a busy lane has its model");
        let controller = model.controller;
        // Built only where needed: a `Mode` is 152 bytes, and copying it
        // twice per lane step was 6 % of a chained sweep.
        let guards = || RunGuards {
            controller,
            mode: self.mode.unwrap_or_default(),
            n_controller: 0,
            has_singular: st.has_singular,
            cfg: self.cfg,
            target: &model.target,
            converge_tol: st.converge_tol,
        };
        let mut g_end = [0.0; 3];
        match monitors {
            Some(g) => g_end = g,
            None => guards().eval(st.t, &self.lane_x(&self.x, l)[..n], &mut g_end),
        }
        let crossed = (0..3).any(|g| Direction::Falling.crossed(st.g_start[g], g_end[g]));
        if crossed {
            let (guards, mode) = (guards(), self.mode.unwrap_or_default());
            // Locate the event on this lane's dense output with the scalar code,
            // as `advance` does: the dense output made ready, then the search.
            self.method.load(&mut self.scalar, l, st, &self.x, &self.x_prev);
            let sys = model.closed_loop(mode, self.m);
            if let Err(e) = self.scalar.prepare_dense(&sys) {
                let x = self.lane_x(&self.x, l)[..n].to_vec();
                return Some(self.summary(l, failure_outcome(e), st.t, x, st.max_u, self.scalar.stats()));
            }
            let stats = self.scalar.stats();
            self.ws.fit(n, 3);
            self.ws.g_start.copy_from_slice(&st.g_start);
            self.ws.g_end.copy_from_slice(&g_end);
            if let Some((index, t)) = earliest_event(&self.scalar, &guards, &mut self.ws, st.t_prev, st.t) {
                let x_event = self.ws.event_state().to_vec();
                let mut max_u = st.max_u;
                if let Some(dt) = self.cfg.output_dt {
                    // as `simulate`: the samples up to the event and the step end's input
                    let mut next = st.next_output;
                    output_samples(&self.scalar, &sys, dt, t, &mut next, &mut max_u);
                    for u in &self.u_end[..self.m] {
                        max_u = max_u.max(u.0[l].abs());
                    }
                }
                emit(&sys, &mut |_| {}, t, &x_event, &mut max_u);
                // as `simulate`: the input at the event point is checked first
                if self.over_limit(max_u) {
                    return Some(self.summary(l, Outcome::InputLimit, t, x_event, max_u, stats));
                }
                let outcome = match index {
                    MON_SINGULAR => {
                        Outcome::Singular { surface: singular_at(controller, t, &x_event, &mode).map_or("?", |s| s.surface).to_string() }
                    }
                    MON_CONVERGED => converged_outcome(controller, t, &x_event, &mode, &self.start[l][..n]),
                    _ => Outcome::LeftDomain,
                };
                return Some(self.summary(l, outcome, t, x_event, max_u, stats));
            }
            // (No event after all: the run goes on, with the dense stages counted.)
            self.lane[l].stats = stats;
        }
        if let Some(dt) = self.cfg.output_dt {
            let st = &self.lane[l];
            if st.next_output <= st.t {
                // the output samples in this step, on its dense output (the scalar code)
                self.method.load(&mut self.scalar, l, st, &self.x, &self.x_prev);
                let sys = model.closed_loop(self.mode.unwrap_or_default(), self.m);
                let st = &mut self.lane[l];
                output_samples(&self.scalar, &sys, dt, st.t, &mut st.next_output, &mut st.max_u);
            }
        }
        let limit = self.cfg.input_limit;
        let st = &mut self.lane[l];
        for u in &self.u_end[..self.m] {
            st.max_u = st.max_u.max(u.0[l].abs());
        }
        // as `simulate` (`Advance::Stopped`): an accepted step whose end exceeds the limit ends the run there
        if limit.is_some_and(|lim| st.max_u > lim) {
            let (t, max_u, stats) = (st.t, st.max_u, st.stats);
            let x = self.lane_x(&self.x, l)[..n].to_vec();
            return Some(self.summary(l, Outcome::InputLimit, t, x, max_u, stats));
        }
        st.g_start = g_end;
        if st.t < self.cfg.t_end {
            return None;
        }
        let (t, max_u, stats) = (st.t, st.max_u, st.stats);
        let x = self.lane_x(&self.x, l)[..n].to_vec();
        Some(self.summary(l, Outcome::Horizon, t, x, max_u, stats))
    }
}

/// The `output_dt` samples of `simulate`'s `emit_step` in the step that
/// `stepper` holds, up to `t_until`: their inputs into `max_u`.
fn output_samples(stepper: &dyn Stepper, sys: &ClosedLoop, dt: f64, t_until: f64, next_output: &mut f64, max_u: &mut f64) {
    let mut x = [0.0; MAX_STATES];
    let x = &mut x[..stepper.x().len()];
    while *next_output <= t_until && *next_output <= stepper.t() {
        if *next_output > stepper.t_prev() || *next_output == stepper.t() {
            stepper.dense(*next_output, x);
            emit(sys, &mut |_| {}, *next_output, x, max_u);
        }
        *next_output += dt;
    }
}

/// `out = x + h * Σ_j a_j k_j` lane-wise, the same operations in the same
/// order as the scalar `lincomb` of the steppers.
#[inline(always)]
fn lincomb<const M: usize>(out: &mut [Batch], x: &[Batch], h: Batch, terms: [(f64, &[Batch]); M]) {
    let n = out.len();
    let x = &x[..n];
    let a = terms.map(|(a, _)| a);
    let k = terms.map(|(_, k)| &k[..n]);
    for i in 0..n {
        let mut s = Batch::splat(0.0);
        for j in 0..M {
            s += k[j][i] * a[j];
        }
        out[i] = x[i] + h * s;
    }
}

/// The error weights $s_i = \mathrm{atol} + \mathrm{rtol}\max(|x_i|, |\hat x_i|)$ of
/// one component on every lane, as the scalar steppers compute them; clears
/// `finite` in lanes whose new value is not finite.
#[inline(always)]
fn error_scale(x: Batch, x_new: Batch, atol: f64, rtol: f64, finite: &mut [bool; LANES]) -> Batch {
    let mut sk = [0.0; LANES];
    for l in 0..LANES {
        sk[l] = atol + rtol * x.0[l].abs().max(x_new.0[l].abs());
        finite[l] &= x_new.0[l].is_finite();
    }
    Lanes(sk)
}
