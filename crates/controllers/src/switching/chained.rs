//! Logic-based switching for the chained system (16): drive any initial
//! state into the set D, then apply (25). The chained-form paper's section 3, (27), repaired.
//!
//! The printed strategy (27) has defects (errata E001-7): phase $u^1$ leaves
//! $x_4 \ne 0$, so $x_3$ drifts during $u^2$ and can cross zero; $u^2$ and
//! $u^4$ are sign (bang-bang) laws that chatter at their targets; the
//! finite-time law of $u^3$ makes the vector field non-Lipschitz at the
//! target; the listed $u^4$ targets $(6/\lambda^2, -3/\lambda)$ are not in D
//! (the text's $(21/\lambda^2, -6/\lambda)$ are); and "$x_3^2+x_4^2+x_6^2 = 0$"
//! is not detectable. Here every phase is a smooth, critically damped PD law
//! that ends at a located guard crossing, phases only move forward (so at
//! most four switches), and each phase's end condition is the next phase's
//! precondition:
//!
//! | mode | goal | $u_1$ | $u_2$ | ends when |
//! |---|---|---|---|---|
//! | 1 | $x_3 \to c \ne 0$, $x_4 \to 0$ | $0$ | $-\omega^2(x_3 - c) - 2\omega x_4$ | $x_3 \approx c$, $x_4 \approx 0$ |
//! | 2 | $x_5 \to x_5^* \ne 0$, $x_6 \to 0$ | $\frac{-\omega^2(x_5 - x_5^*) - 2\omega x_6}{x_3}$ | as mode 1 | $x_5 \approx x_5^*$, $x_6 \approx 0$ |
//! | 3 | $x_3, x_4 \to 0$ ($x_5$ frozen: $u_1 = 0$) | $0$ | $-\omega^2 x_3 - 2\omega x_4$ | $z_4, z_5, z_6$ small against $z_3$ |
//! | 4 | pass through Remark 4's $x^*$: $(x_1, x_2) = (\frac{21}{\lambda^2} s, -\frac{6}{\lambda} s)$, $s = x_5^{1/3}$ | $\ddot r + $ PD on $x_1 - r$ | as mode 3 | $x \in D$ |
//! | 5 | the origin | (25) | (25) | never |
//!
//! With $x_3 \approx c$ in mode 2, $\ddot x_5 = x_3 u_1$ is a double integrator.
//! In mode 4 $x_3 \approx 0$, so $x_5, x_6$ barely move while $u_1$ steers $x_1$.
//! $x^*$ is a state, not an equilibrium ($\dot x_1 = x_2 \ne 0$ there): the paper's
//! sign law $u^4$ cannot settle there; it oscillates or slides, and meets D only
//! for some gains (errata E001-7). So mode 4 tracks a reference $r(t)$, the cubic Hermite arc from the state at
//! mode entry to $x^*$ in time $T$ (then straight on at velocity $x_2^*$), with
//! $u_1 = \ddot r - \omega^2 (x_1 - r) - 2\omega(x_2 - \dot r)$; on the double
//! integrator $\ddot x_1 = u_1$ the tracking error is zero from the start.
//! The start mode is the first whose precondition holds.

use nrfl_core::{Control, Controller, Crossing, Error, Jet, Mode, Plant, Scalar, Singular};
use serde::{Deserialize, Serialize};

use crate::certificates::chained::{Certificate, singular_distance};
use crate::linearizing::chained::{ChainedLinearizing, transform};
use crate::via_form::on_chained_form;

/// Modes of [`ChainedSwitching`] (the paper's $u^1..u^5$ numbering).
pub mod mode {
    pub const SET_X3: u32 = 1;
    pub const SET_X5: u32 = 2;
    pub const ZERO_X3: u32 = 3;
    pub const PLACE_X1: u32 = 4;
    pub const IN_D: u32 = 5;
}

/// Tunable constants of the switching strategy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwitchingParams {
    /// Poles of (25), all at $-\lambda$.
    pub lambda: f64,
    /// Rate of the phase PD laws (both poles at $-\omega$); default $\lambda$.
    pub omega: Option<f64>,
    /// Smallest $|c|$ for $x_3$ in modes 1-2 (keeps $u_1 = \dots / x_3$ bounded).
    pub x3_min: f64,
    /// Smallest $|x_5^*|$ (distance from the singular surface when (25) starts).
    pub x5_min: f64,
    /// Relative tolerance ending each phase (Remark 4's $\epsilon$, made dimensionless).
    pub eta: f64,
    /// Margin of D required to switch to (25) (see [`Certificate::d_margin`]).
    pub d_margin: f64,
    /// Mode 3 drives $x_3, x_4$ down to this fraction of $3\lambda^2 s^2$, $3\lambda^3 s^2$: mode 4's
    /// $u_1$ moves $x_6$ by $\int x_3 u_1\,dt$, which must stay negligible against $x_5$.
    pub eta_zero: f64,
    /// Duration $T$ of mode 4's arc to $x^*$; default $4/\lambda$.
    pub t_place: Option<f64>,
}

impl Default for SwitchingParams {
    fn default() -> Self {
        SwitchingParams { lambda: 1.0, omega: None, x3_min: 1.0, x5_min: 1.0, eta: 0.01, d_margin: 1e-3, eta_zero: 1e-5, t_place: None }
    }
}

/// The repaired switching controller (27).
#[derive(Debug, Clone)]
pub struct ChainedSwitching {
    p: SwitchingParams,
    omega: f64,
    t_place: f64,
    law: ChainedLinearizing,
    cert: Certificate,
}

fn sgn(v: f64) -> f64 {
    if v < 0.0 { -1.0 } else { 1.0 }
}

impl ChainedSwitching {
    pub fn new(p: SwitchingParams) -> Result<Self, Error> {
        let law = ChainedLinearizing::all_poles_at(p.lambda)?;
        let omega = p.omega.unwrap_or(p.lambda);
        let t_place = p.t_place.unwrap_or(4.0 / p.lambda);
        for (key, v) in
            [("controller.omega", omega), ("controller.x3_min", p.x3_min), ("controller.x5_min", p.x5_min), ("controller.t_place", t_place)]
        {
            nrfl_core::error::require_positive(key, v)?;
        }
        if !(p.eta > 0.0 && p.eta < 0.03) {
            // 27 eta < 1 keeps Remark 4's x* inside D (the a5 condition has margin 1 in units of
            // lambda^4 z3 / 24 and the z4, z5, z6 terms add at most 27 eta).
            return Err(Error::invalid("controller.eta", p.eta, "must be in (0, 0.03)"));
        }
        if !(p.eta_zero > 0.0 && p.eta_zero <= p.eta) {
            return Err(Error::invalid("controller.eta_zero", p.eta_zero, "must be in (0, eta]"));
        }
        if !(p.d_margin >= 0.0 && p.d_margin < 0.5) {
            return Err(Error::invalid("controller.d_margin", p.d_margin, "must be in [0, 0.5)"));
        }
        Ok(ChainedSwitching { p, omega, t_place, law, cert: Certificate::new(p.lambda) })
    }

    /// D and W of the final law (25).
    pub fn d_and_w(&self) -> &Certificate {
        &self.cert
    }

    /// Mode 2's target: where $x_5$ would stop under a critically damped
    /// approach, pushed away from the singular surface to at least `x5_min`.
    fn x5_target(&self, x: &[f64]) -> f64 {
        let natural = x[4] + 2.0 * x[5] / self.omega;
        sgn(natural) * natural.abs().max(self.p.x5_min)
    }

    fn enter(&self, id: u32, x: &[f64], c: f64) -> Mode {
        let mut m = Mode::new(id);
        m.memory[0] = c;
        if id == mode::SET_X5 {
            m.memory[1] = self.x5_target(x);
        }
        m
    }

    /// Mode 4 latches its start: time, $x_1$, $x_2$ and $s = x_5^{1/3}$.
    fn enter_place(&self, t: f64, x: &[f64]) -> Mode {
        Mode::with_memory(mode::PLACE_X1, &[t, x[0], x[1], x[4].cbrt()])
    }

    /// Mode 4's reference $(r, \dot r, \ddot r)$ at time `t`: the cubic Hermite
    /// arc from the latched start to $x^*$, then constant velocity.
    pub fn place_reference(&self, t: f64, m: &Mode) -> (f64, f64, f64) {
        let [t4, p0, v0, s] = [m.memory[0], m.memory[1], m.memory[2], m.memory[3]];
        let l = self.p.lambda;
        let (p1, v1) = (21.0 * s / (l * l), -6.0 * s / l);
        let tt = self.t_place;
        let tau = t - t4;
        if tau >= tt {
            return (p1 + v1 * (tau - tt), v1, 0.0);
        }
        let sg = (tau / tt).max(0.0);
        let (s2, s3) = (sg * sg, sg * sg * sg);
        let r = (2.0 * s3 - 3.0 * s2 + 1.0) * p0 + (s3 - 2.0 * s2 + sg) * tt * v0 + (-2.0 * s3 + 3.0 * s2) * p1 + (s3 - s2) * tt * v1;
        let dr = ((6.0 * s2 - 6.0 * sg) * p0
            + (3.0 * s2 - 4.0 * sg + 1.0) * tt * v0
            + (-6.0 * s2 + 6.0 * sg) * p1
            + (3.0 * s2 - 2.0 * sg) * tt * v1)
            / tt;
        let ddr = ((12.0 * sg - 6.0) * p0 + (6.0 * sg - 4.0) * tt * v0 + (-12.0 * sg + 6.0) * p1 + (6.0 * sg - 2.0) * tt * v1) / (tt * tt);
        (r, dr, ddr)
    }

    /// Mode 1 end: $\max(|x_3 - c|, |x_4|/\omega) \le \eta |c|$.
    fn done_set_x3(&self, x: &[f64], c: f64) -> f64 {
        self.p.eta * c.abs() - (x[2] - c).abs().max(x[3].abs() / self.omega)
    }
    /// Mode 2 end: $\max(|x_5 - x_5^*|, |x_6|/\omega) \le \eta |x_5^*|$.
    fn done_set_x5(&self, x: &[f64], x5t: f64) -> f64 {
        self.p.eta * x5t.abs() - (x[4] - x5t).abs().max(x[5].abs() / self.omega)
    }
    /// Mode 3 end: $\max(|z_4|/\lambda, |z_5|/\lambda^2, |z_6|/\lambda^3) \le \eta |z_3|$, so that
    /// Remark 4's $x^*$ is in D, and $|x_3| \le 3\eta_0\lambda^2 s^2$, $|x_4| \le 3\eta_0\lambda^3 s^2$
    /// (as a fraction of the first condition's scale).
    fn done_zero_x3(&self, x: &[f64]) -> f64 {
        let z = transform(x);
        let l = self.p.lambda;
        let worst = (z[3].abs() / l).max(z[4].abs() / (l * l)).max(z[5].abs() / (l * l * l));
        let v = self.p.eta * z[2].abs() - worst;
        let s2 = 3.0 * z[2] * z[2];
        let small = (x[2].abs() / (l * l)).max(x[3].abs() / (l * l * l));
        let v0 = (self.p.eta_zero * s2 - small) / s2 * z[2].abs() * self.p.eta / self.p.eta_zero;
        let g = v.min(v0);
        if g.is_finite() { g } else { -1.0 }
    }
    fn done_place_x1(&self, x: &[f64]) -> f64 {
        self.cert.d_margin(x) - self.p.d_margin
    }

    fn pd<S: Scalar>(&self, e: S, de: S) -> S {
        -(e * (self.omega * self.omega) + de * (2.0 * self.omega))
    }
}

impl<S: Scalar> Control<S> for ChainedSwitching {
    fn control(&self, t: f64, x: &[S], m: &Mode, u: &mut [S]) {
        let (c, x5t) = (m.memory[0], m.memory[1]);
        match m.id {
            mode::SET_X3 => {
                u[0] = S::zero();
                u[1] = self.pd(x[2] - c, x[3]);
            }
            mode::SET_X5 => {
                u[0] = self.pd(x[4] - x5t, x[5]) / x[2];
                u[1] = self.pd(x[2] - c, x[3]);
            }
            mode::ZERO_X3 => {
                u[0] = S::zero();
                u[1] = self.pd(x[2], x[3]);
            }
            mode::PLACE_X1 => {
                let (r, dr, ddr) = self.place_reference(t, m);
                u[0] = self.pd(x[0] - r, x[1] - dr) + ddr;
                u[1] = self.pd(x[2], x[3]);
            }
            _ => self.law.control(t, x, m, u),
        }
    }
}

impl Controller for ChainedSwitching {
    fn on_jets(&self) -> Option<&dyn Control<Jet>> {
        Some(self)
    }
    fn n_states(&self) -> usize {
        6
    }
    fn n_inputs(&self) -> usize {
        2
    }
    /// D and W of the final law (25).
    fn certificate(&self) -> Option<&dyn nrfl_core::Certificate> {
        Some(&self.cert)
    }
    fn switching(&self) -> Option<&dyn nrfl_core::Switching> {
        Some(self)
    }
    fn singular_surface(&self) -> Option<&dyn nrfl_core::SingularSurface> {
        Some(self)
    }
    fn coordinates(&self) -> Option<&dyn nrfl_core::Coordinates> {
        Some(self)
    }
}

impl nrfl_core::Switching for ChainedSwitching {
    /// The first mode whose precondition holds at `x`.
    fn initial_mode(&self, t: f64, x: &[f64]) -> Mode {
        if self.done_place_x1(x) > 0.0 {
            return Mode::new(mode::IN_D);
        }
        if x[4].abs() >= self.p.x5_min * 0.5 || x[4] != 0.0 {
            if self.done_zero_x3(x) > 0.0 {
                return self.enter_place(t, x);
            }
            if x[4].abs() >= self.p.x5_min && x[5].abs() / self.omega <= self.p.eta * x[4].abs() {
                return Mode::new(mode::ZERO_X3);
            }
        }
        if x[2].abs() >= self.p.x3_min && x[3].abs() / self.omega <= self.p.eta * x[2].abs() {
            return self.enter(mode::SET_X5, x, x[2]);
        }
        self.enter(mode::SET_X3, x, sgn(x[2]) * x[2].abs().max(self.p.x3_min))
    }
    fn n_guards(&self, m: &Mode) -> usize {
        usize::from(m.id < mode::IN_D)
    }
    fn guards(&self, _t: f64, x: &[f64], m: &Mode, out: &mut [f64]) {
        if let Some(g) = out.first_mut() {
            *g = match m.id {
                mode::SET_X3 => self.done_set_x3(x, m.memory[0]),
                mode::SET_X5 => self.done_set_x5(x, m.memory[1]),
                mode::ZERO_X3 => self.done_zero_x3(x),
                mode::PLACE_X1 => self.done_place_x1(x),
                _ => 1.0,
            };
        }
    }
    fn guard_crossing(&self, _m: &Mode, _index: usize) -> Crossing {
        Crossing::Rising
    }
    fn on_guard(&self, t: f64, x: &[f64], m: &Mode, _index: usize) -> Mode {
        match m.id {
            mode::SET_X3 => self.enter(mode::SET_X5, x, m.memory[0]),
            mode::SET_X5 => Mode::new(mode::ZERO_X3),
            mode::ZERO_X3 => self.enter_place(t, x),
            _ => Mode::new(mode::IN_D),
        }
    }
    fn mode_name(&self, m: &Mode) -> String {
        match m.id {
            mode::SET_X3 => "u1:set-x3",
            mode::SET_X5 => "u2:set-x5",
            mode::ZERO_X3 => "u3:zero-x3",
            mode::PLACE_X1 => "u4:place-x1",
            _ => "u5:linearizing",
        }
        .into()
    }
}

impl nrfl_core::SingularSurface for ChainedSwitching {
    fn singular(&self, _t: f64, x: &[f64], m: &Mode) -> Option<Singular> {
        match m.id {
            mode::IN_D => Some(Singular { value: singular_distance(x), surface: "x5 = 0" }),
            // mode 2 divides by x3, which mode 1 placed at |c| >= x3_min
            mode::SET_X5 => Some(Singular { value: x[2] / m.memory[0], surface: "x3 = 0 (mode 2)" }),
            _ => None,
        }
    }
}

impl nrfl_core::Coordinates for ChainedSwitching {
    fn names(&self) -> Vec<String> {
        nrfl_core::Coordinates::names(&self.law)
    }
    fn transform(&self, x: &[f64], out: &mut [f64]) {
        nrfl_core::Coordinates::transform(&self.law, x, out)
    }
}

/// Scenario form: `type = "chained-switching"` with [`SwitchingParams`] keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct ChainedSwitchingSpec(pub SwitchingParams);

#[typetag::serde(name = "chained-switching")]
impl nrfl_core::ControllerSpec for ChainedSwitchingSpec {
    fn build(&self, plant: &dyn Plant) -> Result<Box<dyn Controller>, Error> {
        on_chained_form(plant, ChainedSwitching::new(self.0)?, "chained-switching")
    }
}
