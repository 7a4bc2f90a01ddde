//! Dormand–Prince 5(4) (`DOPRI5`), following Hairer, Nørsett & Wanner,
//! *Solving ODEs I*, §II.4–II.6 and the Fortran code `dopri5.f`.

use super::{AdaptiveConfig, OdeSystem, Stats, StepFailure, Stepper, all_finite, check_init, lincomb};

// Nodes c_i.
pub(crate) const C2: f64 = 1.0 / 5.0;
pub(crate) const C3: f64 = 3.0 / 10.0;
pub(crate) const C4: f64 = 4.0 / 5.0;
pub(crate) const C5: f64 = 8.0 / 9.0;

// Coupling coefficients a_ij.
pub(crate) const A21: f64 = 1.0 / 5.0;
pub(crate) const A31: f64 = 3.0 / 40.0;
pub(crate) const A32: f64 = 9.0 / 40.0;
pub(crate) const A41: f64 = 44.0 / 45.0;
pub(crate) const A42: f64 = -56.0 / 15.0;
pub(crate) const A43: f64 = 32.0 / 9.0;
pub(crate) const A51: f64 = 19372.0 / 6561.0;
pub(crate) const A52: f64 = -25360.0 / 2187.0;
pub(crate) const A53: f64 = 64448.0 / 6561.0;
pub(crate) const A54: f64 = -212.0 / 729.0;
pub(crate) const A61: f64 = 9017.0 / 3168.0;
pub(crate) const A62: f64 = -355.0 / 33.0;
pub(crate) const A63: f64 = 46732.0 / 5247.0;
pub(crate) const A64: f64 = 49.0 / 176.0;
pub(crate) const A65: f64 = -5103.0 / 18656.0;
// 5th-order weights b_i (= a_7i, which is what makes the method FSAL; b_2 = 0).
pub(crate) const B1: f64 = 35.0 / 384.0;
pub(crate) const B3: f64 = 500.0 / 1113.0;
pub(crate) const B4: f64 = 125.0 / 192.0;
pub(crate) const B5: f64 = -2187.0 / 6784.0;
pub(crate) const B6: f64 = 11.0 / 84.0;

// Error weights e_i = b_i - b̂_i (difference to the embedded 4th-order solution).
pub(crate) const E1: f64 = 71.0 / 57600.0;
pub(crate) const E3: f64 = -71.0 / 16695.0;
pub(crate) const E4: f64 = 71.0 / 1920.0;
pub(crate) const E5: f64 = -17253.0 / 339200.0;
pub(crate) const E6: f64 = 22.0 / 525.0;
pub(crate) const E7: f64 = -1.0 / 40.0;

// Dense-output coefficients of Hairer's `contd5` (Shampine's 4th-order extension).
const D1: f64 = -12715105075.0 / 11282082432.0;
const D3: f64 = 87487479700.0 / 32700410799.0;
const D4: f64 = -10690763975.0 / 1880347072.0;
const D5: f64 = 701980252875.0 / 199316789632.0;
const D6: f64 = -1453857185.0 / 822651844.0;
const D7: f64 = 69997945.0 / 29380423.0;

/// Initial and minimum `err_prev` of the PI controller (as in dopri5.f).
pub(crate) const ERR_PREV_INIT: f64 = 1e-4;

/// Dormand–Prince 5(4) with FSAL, local extrapolation and dense output.
///
/// Step control (Hairer): with $s_i = \mathrm{atol} + \mathrm{rtol}\max(|x_i|, |\hat x_i|)$,
/// $$\mathrm{err} = \sqrt{\tfrac1n \textstyle\sum_i (e_i / s_i)^2},$$
/// a step is accepted iff $\mathrm{err} \le 1$, and the next step is
/// $h \cdot \mathrm{clamp}(\mathrm{safety}\cdot \mathrm{err}^{-1/5}, f_{\min}, f_{\max})$
/// (no growth right after a rejection; optional PI term, see
/// [`AdaptiveConfig::beta`]). With `beta = 0.04` and `h0` given, the step
/// sequence reproduces `dopri5.f` (checked against its Arenstorf run). A NaN/inf error estimate or state counts
/// as a rejection with the smallest factor.
///
/// Cost: 6 rhs evaluations per attempted step (the 7th is reused as the first
/// of the next step).
pub struct Dopri5 {
    pub(crate) cfg: AdaptiveConfig,
    pub(crate) dim: usize,
    pub(crate) ready: bool,
    pub(crate) t: f64,
    pub(crate) t_prev: f64,
    /// Step proposal for the next attempt.
    pub(crate) h: f64,
    /// Length of the last accepted step (the dense-output interval).
    pub(crate) h_done: f64,
    /// Error of the last accepted step, for the PI term (`facold` in dopri5.f).
    pub(crate) err_prev: f64,
    pub(crate) steps_since_init: usize,
    pub(crate) stats: Stats,
    pub(crate) x: Vec<f64>,
    pub(crate) x_prev: Vec<f64>,
    pub(crate) x_new: Vec<f64>,
    pub(crate) y: Vec<f64>,
    // After an accepted step `k1 = f(t, x)` (FSAL, ready for the next step) and
    // `k7` holds the *old* k1 = f(t_prev, x_prev); k2..k6 are the stages of that step.
    pub(crate) k1: Vec<f64>,
    pub(crate) k2: Vec<f64>,
    pub(crate) k3: Vec<f64>,
    pub(crate) k4: Vec<f64>,
    pub(crate) k5: Vec<f64>,
    pub(crate) k6: Vec<f64>,
    pub(crate) k7: Vec<f64>,
}

impl Dopri5 {
    /// Allocates all buffers for systems of dimension `dim`. The configuration
    /// is validated by `init`.
    pub fn new(dim: usize, cfg: AdaptiveConfig) -> Self {
        let v = || vec![0.0; dim];
        Self {
            cfg,
            dim,
            ready: false,
            t: 0.0,
            t_prev: 0.0,
            h: 0.0,
            h_done: 0.0,
            err_prev: ERR_PREV_INIT,
            steps_since_init: 0,
            stats: Stats::default(),
            x: v(),
            x_prev: v(),
            x_new: v(),
            y: v(),
            k1: v(),
            k2: v(),
            k3: v(),
            k4: v(),
            k5: v(),
            k6: v(),
            k7: v(),
        }
    }

    pub fn config(&self) -> &AdaptiveConfig {
        &self.cfg
    }

    /// Changes the configuration. Tolerances and step bounds apply from the next
    /// step; `h0` and validation take effect at the next `init`/`restart`.
    pub fn set_config(&mut self, cfg: AdaptiveConfig) {
        self.cfg = cfg;
    }

    /// $k_1 = f(t, x)$ at the current point.
    fn rhs_at_x(&mut self, sys: &dyn OdeSystem, t: f64) {
        self.stats.n_rhs += 1;
        sys.rhs(t, &self.x, &mut self.k1);
    }

    fn start(&mut self, sys: &dyn OdeSystem, t0: f64, x0: &[f64], keep_h: bool) -> Result<(), StepFailure> {
        self.ready = false;
        self.cfg.validate()?;
        check_init(self.dim, sys, t0, x0)?;
        self.x.copy_from_slice(x0);
        self.x_prev.copy_from_slice(x0);
        self.t = t0;
        self.t_prev = t0;
        self.h_done = 0.0;
        self.steps_since_init = 0;
        self.err_prev = ERR_PREV_INIT;
        self.rhs_at_x(sys, t0);
        if !all_finite(&self.k1) {
            return Err(StepFailure::NonFinite { t: t0 });
        }
        self.k7.copy_from_slice(&self.k1);
        let keep = keep_h && self.h > 0.0 && self.h.is_finite();
        if !keep {
            self.h = match self.cfg.h0 {
                Some(h0) => h0,
                None => self.initial_step(sys),
            };
        }
        self.h = self.h.min(self.cfg.h_max);
        self.ready = true;
        Ok(())
    }

    /// Hairer's `hinit` with order 5 (see [`super::hairer_initial_step`]).
    fn initial_step(&mut self, sys: &dyn OdeSystem) -> f64 {
        super::hairer_initial_step(sys, self.t, &self.x, &self.k1, 5, &self.cfg, &mut self.y, &mut self.k2, &mut self.stats)
    }

    /// One attempted step of size `h` from `(t, x)`: fills k2..k7 and `x_new`,
    /// returns the weighted error norm (inf if anything became non-finite).
    fn attempt(&mut self, sys: &dyn OdeSystem, h: f64, t_new: f64) -> f64 {
        let t = self.t;
        let eval = |stats: &mut Stats, tt: f64, x: &[f64], out: &mut [f64]| {
            stats.n_rhs += 1;
            sys.rhs(tt, x, out);
        };
        let s = &mut self.stats;
        lincomb(&mut self.y, &self.x, h, [(A21, &self.k1)]);
        eval(s, t + C2 * h, &self.y, &mut self.k2);
        lincomb(&mut self.y, &self.x, h, [(A31, &self.k1), (A32, &self.k2)]);
        eval(s, t + C3 * h, &self.y, &mut self.k3);
        lincomb(&mut self.y, &self.x, h, [(A41, &self.k1), (A42, &self.k2), (A43, &self.k3)]);
        eval(s, t + C4 * h, &self.y, &mut self.k4);
        lincomb(&mut self.y, &self.x, h, [(A51, &self.k1), (A52, &self.k2), (A53, &self.k3), (A54, &self.k4)]);
        eval(s, t + C5 * h, &self.y, &mut self.k5);
        lincomb(&mut self.y, &self.x, h, [(A61, &self.k1), (A62, &self.k2), (A63, &self.k3), (A64, &self.k4), (A65, &self.k5)]);
        // c6 = c7 = 1: evaluate at the exact step end so a truncated last step
        // sees f(t_max, ·).
        eval(s, t_new, &self.y, &mut self.k6);
        lincomb(&mut self.x_new, &self.x, h, [(B1, &self.k1), (B3, &self.k3), (B4, &self.k4), (B5, &self.k5), (B6, &self.k6)]);
        eval(s, t_new, &self.x_new, &mut self.k7);

        let n = self.dim;
        let (x, xn) = (&self.x[..n], &self.x_new[..n]);
        let (k1, k3, k4, k5, k6, k7) = (&self.k1[..n], &self.k3[..n], &self.k4[..n], &self.k5[..n], &self.k6[..n], &self.k7[..n]);
        let (rtol, atol) = (self.cfg.rtol, self.cfg.atol);
        let mut sum = 0.0;
        let mut finite = true;
        for i in 0..n {
            let e = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]);
            let sk = atol + rtol * x[i].abs().max(xn[i].abs());
            sum += (e / sk) * (e / sk);
            finite &= xn[i].is_finite();
        }
        let err = (sum / n.max(1) as f64).sqrt();
        // NaN compares false everywhere; map it (and a non-finite state hidden by
        // an infinite scale) to +inf so the caller sees a plain rejection.
        if finite && err.is_finite() { err } else { f64::INFINITY }
    }
}

impl Stepper for Dopri5 {
    fn dim(&self) -> usize {
        self.dim
    }

    fn init(&mut self, sys: &dyn OdeSystem, t0: f64, x0: &[f64]) -> Result<(), StepFailure> {
        self.start(sys, t0, x0, false)
    }

    fn restart(&mut self, sys: &dyn OdeSystem, t0: f64, x0: &[f64]) -> Result<(), StepFailure> {
        self.start(sys, t0, x0, true)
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
        let cfg = self.cfg;
        let mut rejected = false;
        let mut last_nonfinite = false;
        loop {
            let failure = if self.steps_since_init >= cfg.max_steps {
                Some(StepFailure::TooManySteps { t: self.t })
            } else if self.h.is_nan() || self.h < cfg.h_floor(self.t) {
                Some(if last_nonfinite {
                    StepFailure::NonFinite { t: self.t }
                } else {
                    StepFailure::StepSizeUnderflow { t: self.t, h: self.h }
                })
            } else {
                None
            };
            if let Some(failure) = failure {
                if rejected {
                    // Rejected attempts overwrote the stages of the last accepted
                    // step: collapse its dense output to the current point.
                    self.t_prev = self.t;
                    self.h_done = 0.0;
                }
                return Err(failure);
            }
            // Stretch by up to 1 % to land on t_max instead of leaving a sliver
            // (as dopri5.f does).
            let truncated = self.t + 1.01 * self.h >= t_max;
            let (h, t_new) = if truncated { (t_max - self.t, t_max) } else { (self.h, self.t + self.h) };
            let err = self.attempt(sys, h, t_new);
            self.steps_since_init += 1;
            let exponent = 0.2 - 0.75 * cfg.beta;

            if err <= 1.0 {
                // err = 0 gives +inf here, clamped to fac_max.
                let mut fac = cfg.safety * err.powf(-exponent);
                if cfg.beta != 0.0 {
                    fac *= self.err_prev.powf(cfg.beta);
                }
                fac = fac.clamp(cfg.fac_min, cfg.fac_max);
                self.err_prev = err.max(ERR_PREV_INIT);
                if rejected {
                    fac = fac.min(1.0);
                }
                let mut h_next = h * fac;
                if truncated {
                    // A step shortened to hit t_max says little about the scale;
                    // keep the proposal we had.
                    h_next = h_next.max(self.h);
                }
                self.h = h_next.min(cfg.h_max);
                self.h_done = h;
                self.t_prev = self.t;
                self.t = t_new;
                std::mem::swap(&mut self.x_prev, &mut self.x);
                std::mem::swap(&mut self.x, &mut self.x_new);
                // FSAL: f(t_new, x_new) becomes the next k1; the old k1 moves to
                // k7 for the dense output.
                std::mem::swap(&mut self.k1, &mut self.k7);
                self.stats.n_accepted += 1;
                return Ok(());
            }
            self.stats.n_rejected += 1;
            rejected = true;
            last_nonfinite = !err.is_finite();
            let fac = if err.is_finite() { (cfg.safety * err.powf(-exponent)).max(cfg.fac_min) } else { cfg.fac_min };
            self.h = h * fac;
        }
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

    /// Hairer's `contd5`: with $\theta = (t - t_{prev})/h$, $\theta_1 = 1-\theta$,
    /// $$u(\theta) = r_1 + \theta\big(r_2 + \theta_1(r_3 + \theta(r_4 + \theta_1 r_5))\big),$$
    /// where $r_1 = x_{prev}$, $r_2 = x - x_{prev}$, $r_3 = h f_{prev} - r_2$,
    /// $r_4 = r_2 - h f - r_3$, $r_5 = h\sum_j d_j k_j$. Computed on demand
    /// rather than after every step, since most steps are never interpolated.
    fn dense(&self, t: f64, out: &mut [f64]) {
        let h = self.h_done;
        if h == 0.0 {
            for (o, &x) in out.iter_mut().zip(&self.x) {
                *o = x;
            }
            return;
        }
        let theta = (t - self.t_prev) / h;
        let theta1 = 1.0 - theta;
        let n = out.len().min(self.dim);
        let out = &mut out[..n];
        let (xp, x) = (&self.x_prev[..n], &self.x[..n]);
        // See the field comment: k7 = f at the step start, k1 = f at its end.
        let (f_start, f_end) = (&self.k7[..n], &self.k1[..n]);
        let (k3, k4, k5, k6) = (&self.k3[..n], &self.k4[..n], &self.k5[..n], &self.k6[..n]);
        for i in 0..n {
            let r2 = x[i] - xp[i];
            let r3 = h * f_start[i] - r2;
            let r4 = r2 - h * f_end[i] - r3;
            let r5 = h * (D1 * f_start[i] + D3 * k3[i] + D4 * k4[i] + D5 * k5[i] + D6 * k6[i] + D7 * f_end[i]);
            out[i] = xp[i] + theta * (r2 + theta1 * (r3 + theta * (r4 + theta1 * r5)));
        }
    }

    fn stats(&self) -> Stats {
        self.stats
    }
}
