//! Event location: integrate until a guard function changes sign.
//!
//! Detection is by sign at step ends only (standard practice): a guard that
//! leaves zero and comes back within one step is not seen. Bound the step with
//! [`AdaptiveConfig::h_max`](super::AdaptiveConfig::h_max) if that matters.

use super::{OdeSystem, StepFailure, Stepper};

/// Which sign changes of a guard count as events.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// From negative to non-negative.
    Rising,
    /// From positive to non-positive.
    Falling,
    Either,
}

impl Direction {
    /// Does `before → after` count as a crossing? `before` must be strictly
    /// nonzero: a guard sitting exactly on zero at the start of an interval
    /// (typically right after a restart at its own event) does not re-trigger.
    #[inline]
    pub(crate) fn crossed(self, before: f64, after: f64) -> bool {
        let rising = before < 0.0 && after >= 0.0;
        let falling = before > 0.0 && after <= 0.0;
        match self {
            Self::Rising => rising,
            Self::Falling => falling,
            Self::Either => rising || falling,
        }
    }
}

/// A set of guard functions $g_i(t, x)$, $i < n$; events are their zero crossings.
pub trait Guards {
    fn n_guards(&self) -> usize;
    /// Writes all `n_guards()` values into `out`.
    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]);
    fn direction(&self, i: usize) -> Direction;
}

/// No guards: [`advance`] then just integrates to `t_end`.
pub struct NoGuards;

impl Guards for NoGuards {
    fn n_guards(&self) -> usize {
        0
    }
    fn eval(&self, _t: f64, _x: &[f64], _out: &mut [f64]) {}
    fn direction(&self, _i: usize) -> Direction {
        Direction::Either
    }
}

/// `N` guards given by one closure `g(t, x, out)` and fixed directions.
pub struct FnGuards<F, const N: usize> {
    pub directions: [Direction; N],
    pub g: F,
}

impl<F: Fn(f64, &[f64], &mut [f64]), const N: usize> FnGuards<F, N> {
    pub fn new(directions: [Direction; N], g: F) -> Self {
        Self { directions, g }
    }
}

impl<F: Fn(f64, &[f64], &mut [f64]), const N: usize> Guards for FnGuards<F, N> {
    fn n_guards(&self) -> usize {
        N
    }
    fn eval(&self, t: f64, x: &[f64], out: &mut [f64]) {
        (self.g)(t, x, out)
    }
    fn direction(&self, i: usize) -> Direction {
        self.directions.get(i).copied().unwrap_or(Direction::Either)
    }
}

/// Scratch buffers of [`advance`]; after [`Advance::Event`] it holds the state
/// at the event.
pub struct EventWorkspace {
    /// Event time tolerance relative to $\max(1, |t|)$ (default $10^{-12}$).
    pub time_tol: f64,
    pub(crate) g_start: Vec<f64>,
    pub(crate) g_end: Vec<f64>,
    g_probe: Vec<f64>,
    x_probe: Vec<f64>,
    x_event: Vec<f64>,
    g_event: Vec<f64>,
}

impl EventWorkspace {
    pub fn new(dim: usize, n_guards: usize) -> Self {
        Self {
            time_tol: 1e-12,
            g_start: vec![0.0; n_guards],
            g_end: vec![0.0; n_guards],
            g_probe: vec![0.0; n_guards],
            x_probe: vec![0.0; dim],
            x_event: vec![0.0; dim],
            g_event: vec![0.0; n_guards],
        }
    }

    /// Dense state at the last reported event.
    pub fn event_state(&self) -> &[f64] {
        &self.x_event
    }

    /// All guard values at the last reported event. The triggering guard is
    /// zero or already on its "after" side, so restarting from
    /// [`event_state`](Self::event_state) does not re-trigger it.
    pub fn event_guards(&self) -> &[f64] {
        &self.g_event
    }

    /// Resizes if needed (allocates only when the sizes grow).
    pub(crate) fn fit(&mut self, dim: usize, n_guards: usize) {
        for g in [&mut self.g_start, &mut self.g_end, &mut self.g_probe, &mut self.g_event] {
            g.resize(n_guards, 0.0);
        }
        self.x_probe.resize(dim, 0.0);
        self.x_event.resize(dim, 0.0);
    }
}

/// Outcome of [`advance`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Advance {
    /// Integrated to `t_end` (or `t_end <= t` on entry) without events.
    Reached {
        t: f64,
    },
    /// Guard `index` crossed at `t` (the earliest crossing in the step); the
    /// state there is [`EventWorkspace::event_state`]. The stepper itself sits
    /// at the end of the step that contained the event: continue with
    /// `stepper.restart(sys, t, ws.event_state())` (after applying any jump).
    Event {
        index: usize,
        t: f64,
    },
    /// `on_step` returned `false`; the stepper is at `t`.
    Stopped {
        t: f64,
    },
    Failed(StepFailure),
}

/// Steps `stepper` towards `t_end`, stopping at the first event of `guards`.
///
/// After each accepted step on $[t_a, t_b]$ the guards are evaluated at
/// $t_b$. Guard $i$ fires if its sign changed in its [`Direction`] between
/// the step ends; the crossing is then located on the dense output by the
/// Illinois method to a bracket of width $\le$ `time_tol`$\cdot\max(1,|t|)$, and
/// the reported time is the bracket end on the *after* side. With several
/// guards firing, the earliest crossing wins (each later guard is only searched
/// on $[t_a, t^*]$ of the best crossing so far).
///
/// `on_step` is called after each accepted step that contains no event (so
/// recorded output is monotone and ends before the event); return `false` to
/// stop. Pass `&mut |_| true` to ignore it.
pub fn advance(
    stepper: &mut dyn Stepper,
    sys: &dyn OdeSystem,
    guards: &dyn Guards,
    t_end: f64,
    ws: &mut EventWorkspace,
    on_step: &mut dyn FnMut(&dyn Stepper) -> bool,
) -> Advance {
    if t_end.is_nan() {
        return Advance::Failed(StepFailure::InvalidInput { reason: "t_end is NaN" });
    }
    let n_g = guards.n_guards();
    ws.fit(stepper.dim(), n_g);
    guards.eval(stepper.t(), stepper.x(), &mut ws.g_start);
    while stepper.t() < t_end {
        if let Err(e) = stepper.step(sys, t_end) {
            return Advance::Failed(e);
        }
        let (t_a, t_b) = (stepper.t_prev(), stepper.t());
        guards.eval(t_b, stepper.x(), &mut ws.g_end);
        let any_crossing = (0..ws.g_start.len()).any(|i| guards.direction(i).crossed(ws.g_start[i], ws.g_end[i]));
        if any_crossing {
            if let Err(e) = stepper.prepare_dense(sys) {
                return Advance::Failed(e);
            }
            if let Some((index, t)) = earliest_event(&*stepper, guards, ws, t_a, t_b) {
                return Advance::Event { index, t };
            }
        }
        if !on_step(&*stepper) {
            return Advance::Stopped { t: t_b };
        }
        std::mem::swap(&mut ws.g_start, &mut ws.g_end);
    }
    Advance::Reached { t: stepper.t() }
}

pub(crate) fn earliest_event(
    stepper: &dyn Stepper,
    guards: &dyn Guards,
    ws: &mut EventWorkspace,
    t_a: f64,
    t_b: f64,
) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    // Upper end of the search interval and the guard values there: the step end
    // at first, then the best crossing so far.
    let mut t_hi = t_b;
    ws.g_event.copy_from_slice(&ws.g_end);
    for i in 0..ws.g_start.len() {
        let (g_a, g_hi) = (ws.g_start[i], ws.g_event[i]);
        if !guards.direction(i).crossed(g_a, g_hi) {
            continue;
        }
        let tol = ws.time_tol * t_hi.abs().max(1.0);
        let t_root = illinois(stepper, guards, i, (t_a, g_a), (t_hi, g_hi), tol, ws);
        best = Some((i, t_root));
        t_hi = t_root;
        if t_root == t_b {
            // The interpolant reproduces the step end only up to rounding; use
            // the exact state so the guard signs seen on restart match g_end.
            ws.x_event.copy_from_slice(stepper.x());
        } else {
            stepper.dense(t_root, &mut ws.x_event);
        }
        guards.eval(t_root, &ws.x_event, &mut ws.g_event);
    }
    best
}

/// Illinois (modified regula falsi) on $\varphi(t) = g_i(t, u(t))$, $u$ the
/// dense output, given $\varphi(a)\varphi(b) < 0$ or $\varphi(b) = 0$. Returns
/// a point on the `b` side of the sign change with bracket width $\le$ `tol`.
///
/// Each secant point is kept at least `tol/2` inside the bracket, so a
/// stagnant end still lets the bracket collapse; after 40 iterations it falls
/// back to bisection, which bounds the work on pathological guards.
fn illinois(
    stepper: &dyn Stepper,
    guards: &dyn Guards,
    i: usize,
    (mut a, mut fa): (f64, f64),
    (mut b, mut fb): (f64, f64),
    tol: f64,
    ws: &mut EventWorkspace,
) -> f64 {
    if fb == 0.0 {
        return b;
    }
    let after_positive = fb > 0.0;
    // -1: last update moved `a`; +1: moved `b`.
    let mut last_side = 0i8;
    for iter in 0..200 {
        let width = b - a;
        if width.is_nan() || width <= tol {
            break;
        }
        let mut c: f64 = if iter < 40 { (a * fb - b * fa) / (fb - fa) } else { 0.5 * (a + b) };
        // `max`/`min` (not `clamp`) so a NaN secant point just lands at a + margin.
        let margin = 0.5 * tol;
        c = c.max(a + margin).min(b - margin);
        stepper.dense(c, &mut ws.x_probe);
        guards.eval(c, &ws.x_probe, &mut ws.g_probe);
        let fc = ws.g_probe[i];
        if fc == 0.0 {
            return c;
        }
        let on_after_side = if after_positive { fc > 0.0 } else { fc < 0.0 };
        if on_after_side {
            b = c;
            fb = fc;
            if last_side == 1 {
                fa *= 0.5;
            }
            last_side = 1;
        } else {
            // A NaN guard value lands here too; the bracket still shrinks.
            a = c;
            fa = fc;
            if last_side == -1 {
                fb *= 0.5;
            }
            last_side = -1;
        }
    }
    b
}
