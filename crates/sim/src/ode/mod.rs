//! ODE integration layer: explicit Runge–Kutta steppers with dense output and
//! event (root) location.
//!
//! The module is `std`-only and allocation-free in the hot loop: every buffer
//! is allocated once in a stepper's `new(dim, ..)` (or in
//! [`EventWorkspace::new`]) and reused for every step.
//!
//! * [`Dopri5`]: Dormand–Prince 5(4) with FSAL, Hairer's step-size control and
//!   initial-step heuristic, and the 4th-order continuous extension.
//! * [`Rk4`]: classic fixed-step Runge–Kutta with cubic Hermite dense output.
//! * [`advance`]: drives any [`Stepper`] to a final time while watching guard
//!   functions $g_i(t, x)$ and locating the earliest sign change on the dense
//!   output.
//!
//! Integration is forward in time only ($t_{\max} > t$).
//!
//! ```ignore
//! let sys = FnSystem::new(1, |_t, x: &[f64], dx: &mut [f64]| dx[0] = -x[0]);
//! let mut s = Dopri5::new(1, AdaptiveConfig::default());
//! s.init(&sys, 0.0, &[1.0])?;
//! while s.t() < 1.0 { s.step(&sys, 1.0)?; }
//! ```

pub(crate) mod dop853;
pub(crate) mod dopri5;
pub(crate) mod events;
mod rk4;

#[cfg(test)]
mod tests;

pub use dop853::Dop853;
pub use dopri5::Dopri5;
pub use events::{Advance, Direction, EventWorkspace, FnGuards, Guards, NoGuards, advance};
pub use rk4::Rk4;

use std::fmt;

/// A first-order system $\dot x = f(t, x)$ with $x \in \mathbb{R}^n$.
///
/// `rhs` must write all `dim()` components of `dx`; `x` and `dx` always have
/// length `dim()`. Non-finite output is allowed and is handled by the steppers
/// (step rejection, then [`StepFailure::NonFinite`]).
pub trait OdeSystem {
    fn dim(&self) -> usize;
    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]);
}

impl<T: OdeSystem + ?Sized> OdeSystem for &T {
    fn dim(&self) -> usize {
        (**self).dim()
    }
    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
        (**self).rhs(t, x, dx)
    }
}

/// Adapts a closure `f(t, x, dx)` into an [`OdeSystem`] of a given dimension.
pub struct FnSystem<F> {
    dim: usize,
    f: F,
}

impl<F: Fn(f64, &[f64], &mut [f64])> FnSystem<F> {
    pub fn new(dim: usize, f: F) -> Self {
        Self { dim, f }
    }
}

impl<F: Fn(f64, &[f64], &mut [f64])> OdeSystem for FnSystem<F> {
    fn dim(&self) -> usize {
        self.dim
    }
    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
        (self.f)(t, x, dx)
    }
}

/// Work counters, accumulated over the stepper's lifetime (they survive
/// `init`/`restart`, so a budget can be checked across events by differencing).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Every call of [`OdeSystem::rhs`], including those of rejected steps and
    /// of the initial-step heuristic.
    pub n_rhs: u64,
    pub n_accepted: u64,
    pub n_rejected: u64,
}

/// Why a step could not be taken. The stepper stays at its last accepted point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepFailure {
    /// The controller asked for a step below the floor
    /// ($\max(h_{\min}\max(1,|t|),\ 4\varepsilon|t|)$) after repeated rejections.
    StepSizeUnderflow { t: f64, h: f64 },
    /// The state or derivative became NaN/inf and shrinking the step did not help
    /// (or, for fixed-step methods, immediately).
    NonFinite { t: f64 },
    /// More than `max_steps` step attempts since the last `init`.
    TooManySteps { t: f64 },
    /// Bad configuration or arguments (wrong dimension, non-finite initial
    /// state, `step` before `init`, NaN end time, ...).
    InvalidInput { reason: &'static str },
}

impl fmt::Display for StepFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::StepSizeUnderflow { t, h } => {
                write!(f, "step size underflow at t = {t} (h = {h:e})")
            }
            Self::NonFinite { t } => write!(f, "non-finite state or derivative near t = {t}"),
            Self::TooManySteps { t } => write!(f, "maximum number of steps exceeded at t = {t}"),
            Self::InvalidInput { reason } => write!(f, "invalid input: {reason}"),
        }
    }
}

impl std::error::Error for StepFailure {}

/// Settings of the adaptive steppers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptiveConfig {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Initial step; `None` uses Hairer's `hinit` heuristic (costs one extra rhs call).
    pub h0: Option<f64>,
    /// Upper bound on the step. Use it to bound the gap in which a guard could
    /// cross zero and back unseen (events are detected by sign at step ends).
    pub h_max: f64,
    /// Step floor, relative to $\max(1, |t|)$; a step below it after rejections
    /// is reported as [`StepFailure::StepSizeUnderflow`].
    pub h_min: f64,
    /// Maximum step attempts (accepted + rejected) since the last `init`.
    pub max_steps: usize,
    /// Safety factor of the controller, in $(0, 1)$.
    pub safety: f64,
    /// Smallest step-size ratio $h_{new}/h$, in $(0, 1)$.
    pub fac_min: f64,
    /// Largest step-size ratio $h_{new}/h$, $\ge 1$.
    pub fac_max: f64,
    /// Lund (PI) stabilisation exponent $\beta \in [0, 0.2]$ of `dopri5.f`:
    /// $h_{new}/h = \mathrm{safety}\cdot\mathrm{err}_n^{-(1/5 - 3\beta/4)}\,\mathrm{err}_{n-1}^{\beta}$.
    /// Default 0 (the plain controller); Hairer's default is 0.04.
    pub beta: f64,
}

impl Default for AdaptiveConfig {
    fn default() -> Self {
        Self {
            rtol: 1e-8,
            atol: 1e-10,
            h0: None,
            h_max: f64::INFINITY,
            h_min: 1e-14,
            max_steps: 1_000_000,
            safety: 0.9,
            fac_min: 0.2,
            fac_max: 10.0,
            beta: 0.0,
        }
    }
}

impl AdaptiveConfig {
    /// Same defaults with the given tolerances.
    pub fn with_tol(rtol: f64, atol: f64) -> Self {
        Self { rtol, atol, ..Self::default() }
    }

    fn validate(&self) -> Result<(), StepFailure> {
        // Written as "is valid" predicates so NaN fails every check.
        let finite_nonneg = |v: f64| v.is_finite() && v >= 0.0;
        let checks = [
            (finite_nonneg(self.rtol) && finite_nonneg(self.atol), "tolerances must be finite and non-negative"),
            (self.h_max > 0.0 && finite_nonneg(self.h_min), "need h_max > 0 and finite h_min >= 0"),
            (self.h0.is_none_or(|h0| h0.is_finite() && h0 > 0.0), "h0 must be finite and positive"),
            (self.safety > 0.0 && self.safety < 1.0, "safety must lie in (0, 1)"),
            (self.fac_min > 0.0 && self.fac_min < 1.0 && self.fac_max >= 1.0, "need 0 < fac_min < 1 <= fac_max"),
            ((0.0..=0.2).contains(&self.beta), "beta must lie in [0, 0.2]"),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some(&(_, reason)) => Err(StepFailure::InvalidInput { reason }),
            None => Ok(()),
        }
    }

    /// Smallest admissible controller step at time `t` (never zero, so a
    /// shrinking step always terminates).
    pub(crate) fn h_floor(&self, t: f64) -> f64 {
        (self.h_min * t.abs().max(1.0)).max(4.0 * f64::EPSILON * t.abs()).max(f64::MIN_POSITIVE)
    }
}

/// A one-step method with dense output, usable through `&mut dyn Stepper`.
///
/// Life cycle: `init` at $(t_0, x_0)$, then repeated `step`s; after each
/// successful `step`, `dense` interpolates on $[t_{prev}, t]$.
pub trait Stepper {
    /// Dimension the buffers were allocated for.
    fn dim(&self) -> usize;
    /// (Re)start at $(t_0, x_0)$: evaluates $f(t_0, x_0)$ and chooses the initial step.
    fn init(&mut self, sys: &dyn OdeSystem, t0: f64, x0: &[f64]) -> Result<(), StepFailure>;
    /// Like `init` but keeps the current step-size proposal (if any), saving the
    /// initial-step heuristic. Meant for continuing after an event.
    fn restart(&mut self, sys: &dyn OdeSystem, t0: f64, x0: &[f64]) -> Result<(), StepFailure> {
        self.init(sys, t0, x0)
    }
    /// Takes one accepted step, never beyond `t_max` (lands exactly on it when
    /// it is reached). Rejected attempts are retried internally. Does nothing if
    /// `t_max <= t()`.
    fn step(&mut self, sys: &dyn OdeSystem, t_max: f64) -> Result<(), StepFailure>;
    /// Current time.
    fn t(&self) -> f64;
    /// Current state.
    fn x(&self) -> &[f64];
    /// Start of the last accepted step (equals `t()` right after `init`).
    fn t_prev(&self) -> f64;
    /// Step size that the next `step` will try (before truncation at `t_max`).
    fn step_size(&self) -> f64;
    /// Interpolant of the last accepted step at `t`, written into `out`
    /// (`min(out.len(), dim)` components). Meaningful on $[t_{prev}, t]$;
    /// outside it the polynomial is extrapolated. After a failed `step` the
    /// interpolant may collapse to the constant `x()` (and `t_prev() == t()`).
    fn dense(&self, t: f64, out: &mut [f64]);
    fn stats(&self) -> Stats;
    /// Makes `dense` exact to the method's interpolation order for the last
    /// step, for methods whose interpolant costs extra stages (DOP853). Called
    /// by [`advance`] only when a guard changed sign in the step, so steps
    /// without events pay nothing. Default: nothing to do.
    fn prepare_dense(&mut self, _sys: &dyn OdeSystem) -> Result<(), StepFailure> {
        Ok(())
    }
}

/// Hairer's `hinit` (shared by DOPRI5 and DOP853, `order` 5 or 8): guess $h$
/// such that an explicit Euler step from $(t, x)$ with slope $f_0$ has local
/// error ≈ 0.01 in the weighted norm, using one extra rhs call (into `f1`, with
/// `y` as scratch) to estimate the second derivative. Sums, not means, as in
/// `dopri5.f` / `dop853.f`.
#[allow(clippy::too_many_arguments)]
fn hairer_initial_step(
    sys: &dyn OdeSystem,
    t: f64,
    x: &[f64],
    f0: &[f64],
    order: i32,
    cfg: &AdaptiveConfig,
    y: &mut [f64],
    f1: &mut [f64],
    stats: &mut Stats,
) -> f64 {
    let (rtol, atol) = (cfg.rtol, cfg.atol);
    let scale = |x: f64| atol + rtol * x.abs();
    let (mut dnf, mut dny) = (0.0, 0.0);
    for (&x, &f) in x.iter().zip(f0) {
        let sk = scale(x);
        dnf += (f / sk) * (f / sk);
        dny += (x / sk) * (x / sk);
    }
    let mut h = if dnf <= 1e-10 || dny <= 1e-10 { 1e-6 } else { (dny / dnf).sqrt() * 0.01 };
    h = h.min(cfg.h_max);
    // Explicit Euler step, then f at its end.
    lincomb(y, x, h, [(1.0, f0)]);
    stats.n_rhs += 1;
    sys.rhs(t + h, y, f1);
    let mut der2 = 0.0;
    for ((&x, &f0), &f1) in x.iter().zip(f0).zip(f1.iter()) {
        let d = (f1 - f0) / scale(x);
        der2 += d * d;
    }
    let der2 = der2.sqrt() / h;
    let der12 = der2.abs().max(dnf.sqrt());
    let h1 = if der12 <= 1e-15 { (h * 1e-3).max(1e-6) } else { (0.01 / der12).powf(1.0 / f64::from(order)) };
    let h = (100.0 * h).min(h1).min(cfg.h_max);
    // NaN-safe: `min` drops NaN operands, but guard the degenerate cases anyway.
    if h > 0.0 && h.is_finite() { h } else { 1e-6f64.min(cfg.h_max) }
}

/// `out = x + h * Σ_j a_j k_j` for `M` stage vectors; `M` is a constant so the
/// inner loop unrolls, and the re-slicing to `n` lets the bounds checks go.
#[inline(always)]
fn lincomb<const M: usize>(out: &mut [f64], x: &[f64], h: f64, terms: [(f64, &[f64]); M]) {
    let n = out.len();
    let x = &x[..n];
    let a = terms.map(|(a, _)| a);
    let k = terms.map(|(_, k)| &k[..n]);
    for i in 0..n {
        let mut s = 0.0;
        for j in 0..M {
            s += a[j] * k[j][i];
        }
        out[i] = x[i] + h * s;
    }
}

fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Shared argument checks of `init`.
fn check_init(dim: usize, sys: &dyn OdeSystem, t0: f64, x0: &[f64]) -> Result<(), StepFailure> {
    let bad = |reason| Err(StepFailure::InvalidInput { reason });
    if sys.dim() != dim {
        return bad("system dimension differs from stepper dimension");
    }
    if x0.len() != dim {
        return bad("initial state has the wrong length");
    }
    if !t0.is_finite() || !all_finite(x0) {
        return bad("initial time and state must be finite");
    }
    Ok(())
}
