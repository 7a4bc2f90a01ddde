//! Classic fixed-step 4th-order Runge–Kutta.

use super::{OdeSystem, Stats, StepFailure, Stepper, all_finite, check_init, lincomb};

/// Classic RK4 with a fixed step $h$ and cubic Hermite dense output.
///
/// Steps lie on the grid $t_0 + k h$ (computed by multiplication, so no drift
/// accumulates), except that a step is cut short to land exactly on `t_max`.
/// The derivative at the step end is evaluated eagerly and reused as the first
/// stage of the next step, so a step costs 4 rhs calls and the Hermite
/// interpolant
/// $$u(\theta) = h_{00} x_{prev} + h_{10} h f_{prev} + h_{01} x + h_{11} h f$$
/// needs no extra work; its $O(h^4)$ error matches the method's order.
///
/// A non-finite state or derivative fails the step immediately with
/// [`StepFailure::NonFinite`] (there is no step size to shrink).
pub struct Rk4 {
    h: f64,
    dim: usize,
    ready: bool,
    /// Most steps per `init` (the run's step budget).
    max_steps: u64,
    t0: f64,
    steps_since_init: u64,
    t: f64,
    t_prev: f64,
    h_done: f64,
    stats: Stats,
    x: Vec<f64>,
    x_prev: Vec<f64>,
    x_new: Vec<f64>,
    y: Vec<f64>,
    /// f(t, x), the first stage of the next step.
    f: Vec<f64>,
    f_prev: Vec<f64>,
    f_new: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
}

impl Rk4 {
    /// Allocates all buffers; `h` is validated (finite, positive) by `init`.
    pub fn new(dim: usize, h: f64) -> Self {
        let v = || vec![0.0; dim];
        Self {
            h,
            dim,
            ready: false,
            max_steps: u64::MAX,
            t0: 0.0,
            steps_since_init: 0,
            t: 0.0,
            t_prev: 0.0,
            h_done: 0.0,
            stats: Stats::default(),
            x: v(),
            x_prev: v(),
            x_new: v(),
            y: v(),
            f: v(),
            f_prev: v(),
            f_new: v(),
            k2: v(),
            k3: v(),
            k4: v(),
        }
    }

    /// Stops with [`StepFailure::TooManySteps`] after `n` steps since `init`
    /// (a tiny `h` must not run unbounded).
    pub fn with_max_steps(mut self, n: usize) -> Self {
        self.max_steps = n as u64;
        self
    }

    /// Changes the step; takes effect at the next `init`.
    pub fn set_step(&mut self, h: f64) {
        self.h = h;
        self.ready = false;
    }
}

impl Stepper for Rk4 {
    fn dim(&self) -> usize {
        self.dim
    }

    fn init(&mut self, sys: &dyn OdeSystem, t0: f64, x0: &[f64]) -> Result<(), StepFailure> {
        self.ready = false;
        if !(self.h > 0.0 && self.h.is_finite()) {
            return Err(StepFailure::InvalidInput { reason: "RK4 step must be finite and positive" });
        }
        check_init(self.dim, sys, t0, x0)?;
        self.x.copy_from_slice(x0);
        self.x_prev.copy_from_slice(x0);
        self.t0 = t0;
        self.t = t0;
        self.t_prev = t0;
        self.h_done = 0.0;
        self.steps_since_init = 0;
        self.stats.n_rhs += 1;
        sys.rhs(t0, &self.x, &mut self.f);
        if !all_finite(&self.f) {
            return Err(StepFailure::NonFinite { t: t0 });
        }
        self.f_prev.copy_from_slice(&self.f);
        self.ready = true;
        Ok(())
    }

    fn step(&mut self, sys: &dyn OdeSystem, t_max: f64) -> Result<(), StepFailure> {
        if !self.ready {
            return Err(StepFailure::InvalidInput { reason: "step called before a successful init" });
        }
        if t_max.is_nan() {
            return Err(StepFailure::InvalidInput { reason: "t_max is NaN" });
        }
        if t_max <= self.t {
            return Ok(());
        }
        if self.steps_since_init >= self.max_steps {
            return Err(StepFailure::TooManySteps { t: self.t });
        }
        let t = self.t;
        // Land on t_max when it is within a step (the tiny slack absorbs the
        // rounding of t0 + k h against a t_max that is meant to be on the grid).
        let t_new = if t_max - t <= self.h * (1.0 + 1e-9) { t_max } else { self.t0 + (self.steps_since_init + 1) as f64 * self.h };
        let h = t_new - t;
        if h.is_nan() || h <= 0.0 {
            return Err(StepFailure::StepSizeUnderflow { t, h: self.h });
        }
        let s = &mut self.stats;
        lincomb(&mut self.y, &self.x, h, [(0.5, &self.f)]);
        sys.rhs(t + 0.5 * h, &self.y, &mut self.k2);
        lincomb(&mut self.y, &self.x, h, [(0.5, &self.k2)]);
        sys.rhs(t + 0.5 * h, &self.y, &mut self.k3);
        lincomb(&mut self.y, &self.x, h, [(1.0, &self.k3)]);
        sys.rhs(t_new, &self.y, &mut self.k4);
        const S: f64 = 1.0 / 6.0;
        const D: f64 = 2.0 / 6.0;
        lincomb(&mut self.x_new, &self.x, h, [(S, &self.f), (D, &self.k2), (D, &self.k3), (S, &self.k4)]);
        sys.rhs(t_new, &self.x_new, &mut self.f_new);
        s.n_rhs += 4;
        if !all_finite(&self.x_new) || !all_finite(&self.f_new) {
            s.n_rejected += 1;
            return Err(StepFailure::NonFinite { t });
        }
        s.n_accepted += 1;
        self.steps_since_init += 1;
        self.t_prev = t;
        self.t = t_new;
        self.h_done = h;
        std::mem::swap(&mut self.x_prev, &mut self.x);
        std::mem::swap(&mut self.x, &mut self.x_new);
        std::mem::swap(&mut self.f_prev, &mut self.f);
        std::mem::swap(&mut self.f, &mut self.f_new);
        Ok(())
    }

    fn t(&self) -> f64 {
        self.t
    }

    fn x(&self) -> &[f64] {
        &self.x
    }

    fn t_prev(&self) -> f64 {
        self.t_prev
    }

    fn step_size(&self) -> f64 {
        self.h
    }

    fn dense(&self, t: f64, out: &mut [f64]) {
        let h = self.h_done;
        if h == 0.0 {
            for (o, &x) in out.iter_mut().zip(&self.x) {
                *o = x;
            }
            return;
        }
        let th = (t - self.t_prev) / h;
        let th1 = th - 1.0;
        // Cubic Hermite basis.
        let h00 = (1.0 + 2.0 * th) * th1 * th1;
        let h10 = th * th1 * th1 * h;
        let h01 = th * th * (3.0 - 2.0 * th);
        let h11 = th * th * th1 * h;
        let n = out.len().min(self.dim);
        let out = &mut out[..n];
        let (xp, fp, x, f) = (&self.x_prev[..n], &self.f_prev[..n], &self.x[..n], &self.f[..n]);
        for i in 0..n {
            out[i] = h00 * xp[i] + h10 * fp[i] + h01 * x[i] + h11 * f[i];
        }
    }

    fn stats(&self) -> Stats {
        self.stats
    }
}
