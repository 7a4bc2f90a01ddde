//! Feedback laws compiled once to a register tape ([`nrfl_core::trace`]).
//!
//! A controller built by Taylor mode (the backstepping laws differentiate their
//! virtual controls by jets and Picard iterations at every call) is, once the
//! plant and the gains are fixed, one straight-line program of the state. A
//! [`CompiledLaw`] is that program, traced at build time on
//! [`nrfl_core::trace::Sym`] through the controller's own generic code: every
//! jet coefficient that reaches the torque is computed once, repeated
//! subexpressions are merged, operations on zeros and ones vanish, and the rest
//! runs as a tape on `f64` or on [`Batch`] lanes (8 samples per instruction).
//! The tape performs the direct code's `f64` operations on the same operands in
//! the same order, so its torques equal the jet law's (up to the sign of a
//! zero; tested), and the batched sweep reproduces `--no-batch` bit for bit.
//!
//! Code that branches on values cannot be traced ([`nrfl_core::trace::TraceError`]);
//! a controller then keeps its untraced law ([`CompiledLaw::trace`] returns `None`).

use std::cell::RefCell;
use std::fmt;
use std::sync::Arc;

use nrfl_core::trace::{Scratch, Sym, Tape, TapeStats, trace};
use nrfl_core::{Batch, Scalar};

/// A feedback law as a tape (cheap to clone: the tape is shared).
#[derive(Clone)]
pub struct CompiledLaw {
    tape: Arc<Tape>,
}

impl fmt::Debug for CompiledLaw {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "CompiledLaw({} inputs, {} outputs, {} instructions)",
            self.tape.n_inputs(),
            self.tape.n_outputs(),
            self.stats().instructions
        )
    }
}

/// A compiled law is a function of the controller's other fields: two
/// controllers with equal fields have equal laws.
impl PartialEq for CompiledLaw {
    fn eq(&self, _other: &Self) -> bool {
        true
    }
}

/// A [`CompiledLaw`] traced at its first use, not at build: a parameter
/// sweep builds a controller per sample and, on lanes, traces each one's law
/// together with its plant ([`nrfl_core::Controller::on_symbols`]), so a tape
/// of the law alone would be traced and compiled for nothing (on
/// `flexjoint2-stiffness`: a third of a model's construction).
#[derive(Clone, Default)]
pub struct LazyLaw(std::sync::OnceLock<Option<CompiledLaw>>);

impl LazyLaw {
    /// The law, traced by `trace` the first time (`None` if it does not trace).
    pub fn get_or_trace(&self, trace: impl FnOnce() -> Option<CompiledLaw>) -> Option<&CompiledLaw> {
        self.0.get_or_init(trace).as_ref()
    }
}

impl fmt::Debug for LazyLaw {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0.get() {
            Some(Some(law)) => law.fmt(f),
            Some(None) => f.write_str("LazyLaw(untraceable)"),
            None => f.write_str("LazyLaw(not traced yet)"),
        }
    }
}

/// As [`CompiledLaw`]'s: a function of the controller's other fields.
impl PartialEq for LazyLaw {
    fn eq(&self, _other: &Self) -> bool {
        true
    }
}

thread_local! {
    // One register file per thread and scalar: the controllers are shared
    // (`&self`, `Sync`) by the sweep's threads, each of which evaluates one law.
    static SCRATCH_F64: RefCell<Scratch<f64>> = RefCell::new(Scratch::new());
    static SCRATCH_LANES: RefCell<Scratch<Batch>> = RefCell::new(Scratch::new());
}

impl CompiledLaw {
    /// Traces `law` (inputs: the state; outputs: the plant inputs) at `x0`, or
    /// `None` if the law reads values (then it has to run untraced).
    pub fn trace(x0: &[f64], law: impl FnOnce(&[Sym]) -> Vec<Sym>) -> Option<Self> {
        trace(x0, law).ok().map(|t| CompiledLaw { tape: Arc::new(t) })
    }

    /// The tape (shared).
    pub fn tape(&self) -> &Arc<Tape> {
        &self.tape
    }

    pub fn stats(&self) -> &TapeStats {
        self.tape.stats()
    }

    pub fn n_inputs(&self) -> usize {
        self.tape.n_inputs()
    }

    pub fn n_outputs(&self) -> usize {
        self.tape.n_outputs()
    }

    /// The law at `x` into `u` (`u` NaN on a dimension mismatch: the run then ends non-finite).
    pub fn eval(&self, x: &[f64], u: &mut [f64]) {
        Self::with(&SCRATCH_F64, |s| self.eval_into(x, u, s));
    }

    /// The law on [`Batch`] lanes: each lane is [`CompiledLaw::eval`] of its own state, bit for bit.
    pub fn eval_lanes(&self, x: &[Batch], u: &mut [Batch]) {
        Self::with(&SCRATCH_LANES, |s| self.eval_into(x, u, s));
    }

    fn eval_into<S: Scalar>(&self, x: &[S], u: &mut [S], scratch: &mut Scratch<S>) {
        if self.tape.eval(x, u, scratch).is_err() {
            u.fill(S::cst(f64::NAN));
        }
    }

    /// The law on lanes whose tape inputs are assembled from each lane's plant
    /// state by `assemble(x, inputs)` (`f64` code, lane by lane: e.g. the state
    /// reordered into cascade coordinates, gains appended), `n_inputs` of them;
    /// then one evaluation for all lanes. Each lane equals
    /// `assemble` followed by [`CompiledLaw::eval`], bit for bit.
    pub fn eval_lanes_assembled(&self, x: &[Batch], n_inputs: usize, assemble: impl Fn(&[f64], &mut [f64]), u: &mut [Batch]) {
        use nrfl_core::LANES;
        use nrfl_core::linalg::with_scratch;
        with_scratch(x.len(), |xl: &mut [f64]| {
            with_scratch(n_inputs, |buf: &mut [f64]| {
                with_scratch(n_inputs, |inputs: &mut [Batch]| {
                    for lane in 0..LANES {
                        for (k, v) in xl.iter_mut().enumerate() {
                            *v = x[k].0[lane];
                        }
                        assemble(xl, buf);
                        for (k, v) in buf.iter().enumerate() {
                            inputs[k].0[lane] = *v;
                        }
                    }
                    self.eval_lanes(inputs, u);
                });
            });
        });
    }

    /// Runs `f` with this thread's scratch (a fresh one if it is in use, which
    /// only a law evaluating another law inside itself would cause).
    fn with<S: Scalar>(key: &'static std::thread::LocalKey<RefCell<Scratch<S>>>, f: impl FnOnce(&mut Scratch<S>)) {
        key.with(|cell| match cell.try_borrow_mut() {
            Ok(mut s) => f(&mut s),
            Err(_) => f(&mut Scratch::new()),
        })
    }
}
