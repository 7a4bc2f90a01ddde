//! The global nonregular linearizing controller of the linearization paper, section 3,
//! (20)-(27), for the $n$-link flexible-joint robot [`FlexJoint`] under
//! Assumption 4 ($M_2$ constant, strictly upper triangular, $m_{i,i+1} \ne 0$).
//!
//! **Partial feedback (20)-(21).** The torque
//! $\tau = M_2^T\ddot q_1 + M_3 u + K_e(q_2 - q_1) + F_2$ with
//! $\ddot q_1 = N + M_1^{-1}(K_e q_2 - M_2 u)$ (computed in the branch-free form of
//! [`nrfl_models::flexjoint::flex_plant_input`], equal to the general
//! [`nrfl_core::mechanics::partial_feedback`] to rounding) makes $\ddot q_2 = u$.
//! The whole law, (21) included, is traced once to a tape and runs on lanes.
//!
//! **Backward solution (9), (23).** Write $w = \ddot q_1$ and impose (8),
//! $w = [q_{1,2}, \dots, q_{1,n}, \eta_1]$. Row $n$ of
//! $M_1 w + M_2 u + C_1\dot q_1 + K_e(q_1 - q_2) + G_1 + F_1 = 0$ has no $u$
//! (row $n$ of $M_2$ vanishes) and gives
//! $$\eta_1 = a_n + \delta_n,\qquad a_n = \frac{1}{d_{n,n}}\Big(k_n q_{2,n} - \sum_{i<n} d_{n,i}(q_{1,i+1} - \delta_i)\Big),$$
//! and rows $1..n-1$ give $A\,[u_2, \dots, u_n]^T = \theta$,
//! $\theta_i = k_i q_{2,i} - D_i\rho$, with $A$ the upper-right
//! $(n-1)\times(n-1)$ block of $M_2$ (upper triangular, diagonal
//! $m_{i,i+1}$): $[u_2..u_n] = A^{-1}\theta$. The paper's (24) and (27) print
//! $\Gamma^{-1}\theta$ (errata). Since $D_i\rho = (M_1(w - \delta))_i$ and
//! $M_1\delta = -(C_1\dot q_1 + K_e q_1 + G_1 + F_1)$, $\theta$ and $\eta_1$ are
//! evaluated without inverting $M_1$.
//!
//! **Linearizing output (11), (22), (12).** With $u_2..u_n$ fixed, the closed
//! loop is the field $X$ of (23) plus $u_1$ on $\ddot q_{2,1}$;
//! $h = q_{1,1}$ has relative degree $4n$ and
//! $z = [h, L_X h, \dots, L_X^{4n-1} h] = [q_{1,1}, \dot q_{1,1}, \dots, q_{1,n}, \dot q_{1,n}, \eta_1, \dots, \eta_{2n}]$.
//! $z$, $L_X^{4n} h = L_X\eta_{2n}$ and $\gamma_1 = \partial\eta_{2n}/\partial\dot q_{2,1}$
//! (the decoupling coefficient) come from the Taylor-mode engine
//! ([`nrfl_core::lie::flow_jets`]) on jets of the field $X$, with no
//! hand-derived $\eta_k$. Then (23), (26):
//! $$u_1 = \frac{v - L_X\eta_{2n}}{\gamma_1},\qquad v = -\sum_{i=1}^{4n} l_i z_i,$$
//! so $\dot z = [z_2, \dots, z_{4n}, v]$ (25). (24) and (27) print $M_3$ in
//! front of the $v$ term where (20) gives $M_3 - M_2^T M_1^{-1} M_2$: the same,
//! since the first column of $M_2$ vanishes ($M_2 e_1 = 0$).

use nrfl_core::hurwitz::gains_all_at;
use nrfl_core::mechanics::MechanicsOf;
use nrfl_core::trace::Sym;
use nrfl_core::{Control, Controller, Dims, Error, Jet, Mode, Plant, Scalar};
use nrfl_models::FlexJoint;
use serde::{Deserialize, Serialize};

use crate::backstepping::design::{self as path_design, Horizon, Regulation};
use crate::compiled::{CompiledLaw, LazyLaw};

pub use super::{Linearization, TorqueModel};

/// The controller (27) (corrected) for a [`FlexJoint`] plant.
#[derive(Debug, Clone)]
pub struct FlexJointLinearizing {
    plant: FlexJoint,
    /// $l_1..l_{4n}$ of (26).
    pub gains: Vec<f64>,
    /// The cascade input $[x, l] \mapsto u$ of (23), (26) traced to a tape
    /// ([`crate::compiled`]) with the gains as inputs (so it holds for any
    /// `gains`), at its first use; the jet code is the definition and the fallback.
    compiled: LazyLaw,
    /// The whole law $[x, l] \mapsto \tau$: the cascade input, then the motor
    /// torque (21) in the explicit branch-free form of
    /// [`nrfl_models::flexjoint::flex_plant_input`], as one tape (on `f64` and
    /// lanes), at its first use (a family sweep's lanes trace the law with the
    /// plant instead, [`Controller::on_symbols`]).
    compiled_torque: LazyLaw,
    /// The planned path's horizon rule, if the run tracks one ([`Self::with_path`]).
    path: Option<Horizon>,
}

impl FlexJointLinearizing {
    /// Checks the plant, Assumption 4, the gains' length and the relative degree at a probe state.
    pub fn new(plant: FlexJoint, gains: Vec<f64>) -> Result<Self, Error> {
        plant.validate()?;
        plant.check_assumption_4().map_err(|e| {
            Error::NotApplicable(format!("the linearization paper's Assumption 4 fails, the output q1_1 has no relative degree 4n: {e}"))
        })?;
        let n = plant.n_links();
        super::check_gains(&gains, 4 * n)?;
        let c = FlexJointLinearizing { plant, gains, compiled: LazyLaw::default(), compiled_torque: LazyLaw::default(), path: None };
        let probe: Vec<f64> = (0..4 * n).map(|i| 0.1 + 0.05 * i as f64).collect();
        let l = c.linearization(&probe);
        if !l.gamma1.is_finite() || l.gamma1.abs() <= 1e-12 {
            return Err(Error::NotApplicable(format!(
                "the output q1_1 does not reach relative degree {} (decoupling coefficient {})",
                4 * n,
                l.gamma1
            )));
        }
        Ok(c)
    }

    /// All closed-loop poles at $-\lambda$.
    pub fn all_poles_at(plant: FlexJoint, lambda: f64) -> Result<Self, Error> {
        let n = plant.n_links();
        let gains = gains_all_at(lambda, 4 * n).map_err(|e| Error::invalid("controller.lambda", lambda, e.to_string()))?;
        Self::new(plant, gains)
    }

    /// The gains from the spectrum of $X$ at rest by the default rule of
    /// [`nrfl_core::design`] (`auto` keys unset) and the design record.
    pub fn auto(plant: FlexJoint, auto: super::AutoKeys) -> Result<(Self, super::Design), Error> {
        let n = plant.n_links();
        let mut c = Self::new(plant, vec![1.0; 4 * n])?;
        let d = super::design_gains(None, None, auto, &c.open_loop_jacobian(), 4 * n, Some(&|s| c.lqr_problem(s)))?;
        c.gains = d.gains.clone();
        Ok((c, d))
    }

    /// The rest point of [`Controller::equilibrium`], the origin when that is `None`.
    pub fn rest(&self) -> Vec<f64> {
        self.equilibrium().unwrap_or_else(|| vec![0.0; 4 * self.n()])
    }

    /// $\partial X/\partial x$ at rest ($u_1 = 0$), row-major $4n \times 4n$, by
    /// first-order jets through the backward solution (23). Its characteristic
    /// polynomial is the one of $L_X^{4n}h = -\sum a_i z_i$ linearized.
    pub fn open_loop_jacobian(&self) -> Vec<f64> {
        nrfl_core::design::jacobian(|x, out| self.field(x, nrfl_core::Jet::constant(0.0), out), &self.rest())
    }

    /// The LQR problem of [`super::AutoRule::Lqr`] at rest: $\dot x = Ax + bu_1$ with
    /// $A$ = [`Self::open_loop_jacobian`] and $b = \partial X/\partial u_1$, the state cost of
    /// Bryson's rule on $x - x_e = [\delta q, \dot q]$, and the cost of the motor
    /// torques (21) $\tau \approx \tau_e + Cx + Du_1$ linearized through the backward
    /// solution (23) (all by first-order jets).
    pub fn lqr_problem(&self, scales: &super::LqrScales) -> nrfl_core::design::LqrProblem {
        let (n, r) = (self.n(), 4 * self.n());
        let xe = self.rest();
        let xu: Vec<f64> = xe.iter().copied().chain([0.0]).collect();
        let field = |xu: &[Jet], out: &mut [Jet]| self.field(&xu[..r], xu[r], out);
        let fx = nrfl_core::design::jacobian_of_map(field, &xu, r);
        let (a, b): (Vec<f64>, Vec<f64>) = {
            let a = (0..r * r).map(|ij| fx[(ij / r) * (r + 1) + ij % r]).collect();
            let b = (0..r).map(|i| fx[i * (r + 1) + r]).collect();
            (a, b)
        };
        let torque = |xu: &[Jet], tau: &mut [Jet]| {
            let mut w = vec![Jet::constant(0.0); n];
            let mut u = vec![Jet::constant(0.0); n];
            self.backward(&xu[..r], &mut w, &mut u);
            u[0] = xu[r];
            nrfl_models::flexjoint::flex_plant_input(&self.plant, &xu[..r], &u, tau);
        };
        let tx = nrfl_core::design::jacobian_of_map(torque, &xu, n);
        let c: Vec<f64> = (0..n * r).map(|ij| tx[(ij / r) * (r + 1) + ij % r]).collect();
        let d: Vec<f64> = (0..n).map(|i| tx[i * (r + 1) + r]).collect();
        let state_scales: Vec<f64> = (0..r).map(|i| if i < 2 * n { scales.angle } else { scales.rate }).collect();
        let mut p = nrfl_core::design::LqrProblem::with_state_scales(a, b, r, 1, &state_scales);
        p.add_output_cost(&c, &d, &vec![scales.torque; n]);
        p
    }

    pub fn plant(&self) -> &FlexJoint {
        &self.plant
    }

    fn n(&self) -> usize {
        self.plant.n_links()
    }

    /// The backward solution (9)/(23) at $x = [q, \dot q]$: writes
    /// $w = \ddot q_1 = [q_{1,2}, \dots, q_{1,n}, \eta_1]$ and $u_{2..n} = A^{-1}\theta$
    /// (into `u[1..]`; `u[0]` is left alone).
    pub fn backward<S: Scalar>(&self, x: &[S], w: &mut [S], u: &mut [S]) {
        let n = self.n();
        let nq = 2 * n;
        let (q, qd) = (&x[..nq], &x[nq..2 * nq]);
        let mut m = vec![S::zero(); nq * nq];
        MechanicsOf::<S>::mass_matrix(&self.plant, q, &mut m);
        let mut b = vec![S::zero(); nq];
        MechanicsOf::<S>::bias(&self.plant, q, qd, &mut b);
        let d = |i: usize, j: usize| m[i * nq + j];
        w[..n - 1].copy_from_slice(&q[1..n]);
        // row n: sum_j d_nj w_j + bias_n = 0
        let mut s = b[n - 1];
        for j in 0..n - 1 {
            s += d(n - 1, j) * w[j];
        }
        w[n - 1] = -s / d(n - 1, n - 1);
        // rows i < n: (M2 u)_i = theta_i = -(M1 w + bias)_i; back substitution on A
        for i in (0..n - 1).rev() {
            let mut th = b[i];
            for j in 0..n {
                th += d(i, j) * w[j];
            }
            let mut r = -th;
            for j in i + 2..n {
                r -= u[j] * self.plant.m2[i][j];
            }
            u[i + 1] = r / self.plant.m2[i][i + 1];
        }
    }

    /// The closed-loop field $X$ of (23) plus $u_1$ (on `q2_1`'s acceleration).
    fn field<S: Scalar>(&self, x: &[S], u1: S, out: &mut [S]) {
        let n = self.n();
        let nq = 2 * n;
        let mut w = vec![S::zero(); n];
        let mut u = vec![S::zero(); n];
        self.backward(x, &mut w, &mut u);
        u[0] = u1;
        out[..nq].copy_from_slice(&x[nq..2 * nq]);
        out[nq..nq + n].copy_from_slice(&w);
        out[nq + n..2 * nq].copy_from_slice(&u);
    }

    /// $z$, $L_X^{4n} h$ and $\gamma_1$ at `x` by the Taylor-mode engine.
    pub fn linearization(&self, x: &[f64]) -> Linearization {
        super::linearization_of(|wj, u1, out| self.field(wj, u1, out), x, 4 * self.n())
    }

    /// $u = [u_1, A^{-1}\theta]$ of (23) with $v = -Lz$ (26): the input of (21),
    /// by the jet code (the definition the compiled law is checked against).
    pub fn cascade_input(&self, x: &[f64], u: &mut [f64]) {
        self.cascade_input_of(x, &self.gains, u);
    }

    /// [`Self::cascade_input`] over any coefficient scalar, the gains $l$ given:
    /// the backward solution, the flow jets and the sum, no branch on a value.
    pub fn cascade_input_of<S: Scalar>(&self, x: &[S], gains: &[S], u: &mut [S]) {
        let n = self.n();
        let mut w = vec![S::zero(); n];
        self.backward(x, &mut w, u);
        let (z, lf_r, gamma1) = super::linearization_terms(|wj, u1, out| self.field(wj, u1, out), x, 4 * n);
        let mut lz = S::zero();
        for i in 0..4 * n {
            lz += gains[i] * z[i];
        }
        u[0] = (-lz - lf_r) / gamma1;
    }

    /// Traces $[x, l] \mapsto u$ at the rest point (the tape holds everywhere).
    fn trace(&self) -> Option<CompiledLaw> {
        let r = 4 * self.n();
        let x0: Vec<f64> = self.rest().into_iter().chain(self.gains.iter().copied()).collect();
        CompiledLaw::trace(&x0, |xl| {
            let mut u = vec![Sym::zero(); self.n()];
            self.cascade_input_of(&xl[..r], &xl[r..], &mut u);
            u
        })
    }

    /// The whole law $[x, l] \mapsto \tau$ traced (`None` if tracing failed).
    fn trace_whole(&self) -> Option<CompiledLaw> {
        let (n, r) = (self.n(), 4 * self.n());
        let x0: Vec<f64> = self.rest().into_iter().chain(self.gains.iter().copied()).collect();
        CompiledLaw::trace(&x0, |xl| {
            let mut u = vec![Sym::zero(); n];
            self.cascade_input_of(&xl[..r], &xl[r..], &mut u);
            let mut tau = vec![Sym::zero(); n];
            nrfl_models::flexjoint::flex_plant_input(&self.plant, &xl[..r], &u, &mut tau);
            tau
        })
    }

    /// The whole compiled law (`None` if tracing failed).
    pub fn compiled_torque(&self) -> Option<&CompiledLaw> {
        self.compiled_torque.get_or_trace(|| self.trace_whole())
    }

    /// The torque by the parts: the compiled cascade input (or the jet code),
    /// then (21) on `f64` (what the whole law is checked against).
    pub fn torque_by_parts(&self, x: &[f64], tau: &mut [f64]) {
        let n = self.n();
        let mut u = vec![0.0; n];
        match self.compiled() {
            Some(law) => {
                let xl: Vec<f64> = x[..4 * n].iter().chain(&self.gains).copied().collect();
                law.eval(&xl, &mut u);
            }
            None => self.cascade_input(x, &mut u),
        }
        nrfl_models::flexjoint::flex_plant_input(&self.plant, &x[..4 * n], &u, tau);
    }

    /// `[x, l]` for the whole compiled law, in `buf`.
    fn whole_inputs(&self, x: &[f64], buf: &mut [f64]) {
        let r = 4 * self.n();
        buf[..r].copy_from_slice(&x[..r]);
        buf[r..].copy_from_slice(&self.gains);
    }

    /// The compiled cascade input (inputs: the state, then the gains; `None` if tracing failed).
    pub fn compiled(&self) -> Option<&CompiledLaw> {
        self.compiled.get_or_trace(|| self.trace())
    }

    /// Track a planned path for $h = q_{1,1}$ from the run's start instead of
    /// regulating $z$ from a step ([`path_design`]: the polynomial of degree
    /// $2\cdot 4n - 1$ matching $z(t_0)$ and resting at $t_0 + T$).
    pub fn with_path(mut self, horizon: Horizon) -> Result<Self, Error> {
        self.path = Some(horizon.check()?);
        Ok(self)
    }

    /// The planned path's horizon rule, if the run tracks one.
    pub fn path(&self) -> Option<Horizon> {
        self.path
    }

    /// The rest value of $h = q_{1,1}$ (0: the equilibrium has $q_1 = 0$).
    fn rest_value(&self) -> f64 {
        self.rest()[0]
    }

    /// The run's start mode: latches the path from the start `x` at `t0`
    /// (step regulation: the default mode).
    pub fn start_mode(&self, t0: f64, x: &[f64]) -> Mode {
        let Some(h) = self.path else { return Mode::default() };
        let r = 4 * self.n();
        let z = self.linearization(x).z;
        let taylor: Vec<f64> = (0..r).map(|k| z[k] / nrfl_core::jet::factorial(k)).collect();
        let rest = self.rest_value();
        let horizon = match h {
            Horizon::Fixed(t) => t,
            Horizon::Budget(b) => self.torque_model().horizon_for_budget(&taylor, rest, b),
            Horizon::LeastPeak => self.torque_model().horizon_for_budget(&taylor, rest, 0.0),
        };
        path_design::path_mode(t0, horizon, &path_design::path_coefficients(&taylor, rest, horizon))
    }

    /// What the planned path from the start `x0` holds: its horizon $T$ and the
    /// peak torque [`TorqueModel`] predicts along it (`None` under step regulation).
    pub fn path_prediction(&self, x0: &[f64]) -> Option<(f64, f64)> {
        self.path?;
        let r = 4 * self.n();
        let mode = self.start_mode(0.0, x0);
        let (_, horizon, _) = path_design::latched_path(&mode, r)?;
        let z = self.linearization(x0).z;
        let taylor: Vec<f64> = (0..r).map(|k| z[k] / nrfl_core::jet::factorial(k)).collect();
        Some((horizon, self.torque_model().peak_on_path(&taylor, self.rest_value(), horizon)))
    }

    /// The chain input $v$ at time `t` in `mode`: $-Lz$ (26) under step
    /// regulation; on a latched path $r$,
    /// $v = r^{(4n)} - \sum_i l_i\,(z_i - r^{(i-1)})$, so the error $z - (r, \dots, r^{(4n-1)})$
    /// obeys the designed chain and starts at 0. Returns $v$ and the linearization at `x`.
    fn v_at(&self, t: f64, x: &[f64], mode: &Mode) -> (f64, Linearization) {
        let r = 4 * self.n();
        let lin = self.linearization(x);
        let v = match path_design::latched_path(mode, r) {
            Some((t0, horizon, q)) => {
                let rj = path_design::reference_jet(q, self.rest_value(), t0, horizon, t, r + 1);
                rj.derivative(r) - (0..r).map(|i| self.gains[i] * (lin.z[i] - rj.derivative(i))).sum::<f64>()
            }
            None => -(0..r).map(|i| self.gains[i] * lin.z[i]).sum::<f64>(),
        };
        (v, lin)
    }

    /// The torque at time `t` in `mode` by the jet code: the chain input of
    /// `Self::v_at`, $u_1 = (v - L_X^{4n}h)/\gamma_1$ (23), the backward solution, (21).
    pub fn torque_at(&self, t: f64, x: &[f64], mode: &Mode, tau: &mut [f64]) {
        let n = self.n();
        let (v, lin) = self.v_at(t, x, mode);
        let mut w = vec![0.0; n];
        let mut u = vec![0.0; n];
        self.backward(x, &mut w, &mut u);
        u[0] = (v - lin.lf_r) / lin.gamma1;
        nrfl_models::flexjoint::flex_plant_input(&self.plant, &x[..4 * n], &u, &mut tau[..n]);
    }

    /// The torque as a function of the state and the chain input, $\tau(x, v)$,
    /// linearized at rest together with the coordinates $z = \Phi(x)$ ([`TorqueModel`]).
    pub fn torque_model(&self) -> TorqueModel {
        let (n, r) = (self.n(), 4 * self.n());
        let xe = self.rest();
        let tau_xv = |x: &[f64], v: f64, tau: &mut [f64]| {
            let lin = self.linearization(x);
            let mut w = vec![0.0; n];
            let mut u = vec![0.0; n];
            self.backward(x, &mut w, &mut u);
            u[0] = (v - lin.lf_r) / lin.gamma1;
            nrfl_models::flexjoint::flex_plant_input(&self.plant, &x[..r], &u, tau);
        };
        TorqueModel::at_rest(&xe, n, tau_xv, |x: &[f64], z: &mut [f64]| z.copy_from_slice(&self.linearization(x).z))
    }
}

impl Control<f64> for FlexJointLinearizing {
    fn control(&self, t: f64, x: &[f64], mode: &Mode, tau: &mut [f64]) {
        let n = self.n();
        match self.compiled_torque() {
            _ if mode.id == path_design::MODE_PATH => self.torque_at(t, x, mode, tau),
            Some(law) => nrfl_core::linalg::with_scratch(4 * n + self.gains.len(), |buf: &mut [f64]| {
                self.whole_inputs(x, buf);
                law.eval(buf, &mut tau[..n]);
            }),
            None => self.torque_by_parts(x, tau),
        }
    }
}

/// The whole step law on symbols (what [`FlexJointLinearizing::compiled_torque`]
/// traces, with the gains as constants instead of inputs), for a sweep to
/// trace it with the plant ([`Controller::on_symbols`]).
impl Control<Sym> for FlexJointLinearizing {
    fn control(&self, _t: f64, x: &[Sym], _mode: &Mode, tau: &mut [Sym]) {
        let (n, r) = (self.n(), 4 * self.n());
        let gains: Vec<Sym> = self.gains.iter().map(|&l| Sym::cst(l)).collect();
        let mut u = vec![Sym::zero(); n];
        self.cascade_input_of(&x[..r], &gains, &mut u);
        nrfl_models::flexjoint::flex_plant_input(&self.plant, &x[..r], &u, &mut tau[..n]);
    }
}

/// The whole compiled law on lanes ([`Controller::on_lanes`]).
impl Control<nrfl_core::Batch> for FlexJointLinearizing {
    fn control(&self, _t: f64, x: &[nrfl_core::Batch], _mode: &Mode, u: &mut [nrfl_core::Batch]) {
        let Some(law) = self.compiled_torque() else {
            u.fill(nrfl_core::Batch::splat(f64::NAN));
            return;
        };
        let n = self.n();
        law.eval_lanes_assembled(x, 4 * n + self.gains.len(), |xl, buf| self.whole_inputs(xl, buf), &mut u[..n]);
    }
}

impl Controller for FlexJointLinearizing {
    fn n_states(&self) -> usize {
        self.plant.n_states()
    }
    /// The whole compiled step law, time-invariant and branch-free: sweeps batch it
    /// (a planned path depends on time and the start: it runs on `f64`).
    fn on_lanes(&self) -> Option<&dyn Control<nrfl_core::Batch>> {
        (self.path.is_none() && self.compiled_torque().is_some()).then_some(self as &dyn Control<nrfl_core::Batch>)
    }
    fn switching(&self) -> Option<&dyn nrfl_core::Switching> {
        self.path.as_ref().map(|_| self as &dyn nrfl_core::Switching)
    }
    /// The whole compiled step law, inputs `[x, l]`: the gains are fixed inputs.
    fn straight_line(&self) -> Option<nrfl_core::StraightLine<'_>> {
        let law = self.compiled_torque().filter(|_| self.path.is_none())?;
        Some(nrfl_core::StraightLine { tape: law.tape(), fixed: &self.gains })
    }
    /// The whole step law on symbols, the gains as constants (without a path).
    fn on_symbols(&self) -> Option<&dyn Control<Sym>> {
        self.path.is_none().then_some(self as &dyn Control<Sym>)
    }
    fn n_inputs(&self) -> usize {
        self.plant.n_inputs()
    }
    /// $z = 0$: $q_1 = 0$ at rest, the springs holding gravity,
    /// $q_{2,i} = G_{1,i}(0)/k_i$ (the origin for a horizontal arm).
    fn equilibrium(&self) -> Option<Vec<f64>> {
        let n = self.n();
        let mut b = vec![0.0; 2 * n];
        MechanicsOf::<f64>::bias(&self.plant, &vec![0.0; 2 * n], &vec![0.0; 2 * n], &mut b);
        if b[..n].iter().all(|&g| g == 0.0) {
            return None;
        }
        let mut x = vec![0.0; 4 * n];
        for i in 0..n {
            x[n + i] = b[i] / self.plant.stiffness[i];
        }
        Some(x)
    }
    fn coordinates(&self) -> Option<&dyn nrfl_core::Coordinates> {
        Some(self)
    }
}

path_design::path_switching!(for FlexJointLinearizing);

impl nrfl_core::Coordinates for FlexJointLinearizing {
    fn names(&self) -> Vec<String> {
        (1..=4 * self.n()).map(|i| format!("z{i}")).collect()
    }
    fn transform(&self, x: &[f64], out: &mut [f64]) {
        let z = self.linearization(x).z;
        let k = out.len().min(z.len());
        out[..k].copy_from_slice(&z[..k]);
    }
}

/// Scenario form: `type = "flexjoint-linearizing"` with, by default, the
/// automatic design of [`nrfl_core::design`] (optional `damping`, `min_decay`);
/// or `lambda` (all $4n$ poles at $-\lambda$) or `poles` ($4n$ pairs `[re, im]`).
///
/// All poles at one $-\lambda$ turns a spring-loaded start into a peaking
/// transient ($z_k(0) \sim \omega^{k-1}\delta$ with spring modes $\omega$ up to
/// ~40 rad/s; errata, Ge-Sun-Lee, n = 4); the automatic rule keeps the poles at
/// the spectrum of $X$ linearized at rest, mirrored and damped. `design = "lqr"`
/// (keys `angle_scale`, `rate_scale`, `torque_scale`, `min_decay`) places the poles of
/// the LQR of $u_1$ with Bryson weights on the angles, rates and all motor torques
/// instead ([`super::AutoRule::Lqr`]): better from spring-loaded starts, worse from
/// starts with the springs at rest (`docs/pole-design.md`).
///
/// `regulation = "path"` tracks a planned path $r(t)$ for $h = q_{1,1}$ instead
/// ([`FlexJointLinearizing::with_path`]; the polynomial of degree $8n - 1$ of
/// [`crate::backstepping::design`] that matches $z(t_0)$ and rests at $t_0 + T$), with
/// $v = r^{(4n)} - \sum_i l_i (z_i - r^{(i-1)})$: the chain error starts at 0 and stays
/// at the integration error. $T$ is `horizon`, or the shortest horizon whose torque
/// predicted by [`TorqueModel`] (the law linearized at rest in $z$ and $v$, drift
/// included) fits `torque_budget`, or by default the horizon of least predicted peak.
/// **Opt-in: measured, it peaks higher than the step.** On the 3-link arm from the
/// scenario's start the step peaks at 1.9 N m, the path at 32 N m (default horizon
/// 3.48 s; budgets of 100 and 200 N m pick horizons that peak at 5,000 and 3e5 N m:
/// the linear prediction holds near rest only); from the spring-loaded start
/// `q = [0.6, 0, 0.1, 0.3, -0.2, 0.1]` (step: 66 N m) no horizon of 0.1-16 s
/// converges; on the 4-link arm 8.5e6 N m against 0.97. The path matches the start's
/// $4n$ derivatives, whose spring modes grow as $\omega^k$, and its Taylor terms grow
/// as $T^k$: short horizons need a large $r^{(4n)}$, long ones follow the start's
/// Taylor polynomial away from rest.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlexJointLinearizingSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub poles: Option<Vec<[f64; 2]>>,
    /// $\zeta$ of the automatic rule (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<f64>,
    /// $\sigma_{\min}$ of the spectrum rule, 1/s (default 2); the LQR's degree of stability $\alpha$ (default 0.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_decay: Option<f64>,
    /// The automatic rule: `"spectrum"` (default) or `"lqr"` ([`super::AutoRule`]).
    /// (These keys repeat in both linearizing specs, read by `auto_keys_of!`:
    /// serde's `flatten` does not work with `deny_unknown_fields`.)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design: Option<super::AutoRule>,
    /// Bryson scales of `design = "lqr"` ([`super::LqrScales`]): rad, rad/s, N m (defaults 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle_scale: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_scale: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_scale: Option<f64>,
    /// `"step"` (regulate $z$ to 0, the paper's (26)) or `"path"` (track a planned path for $h$).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub regulation: Option<Regulation>,
    /// The path's horizon, s (with `regulation = "path"`; default: from `torque_budget`,
    /// or without one the horizon of least predicted peak torque).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon: Option<f64>,
    /// The torque budget of the horizon rule, N m ([`TorqueModel::horizon_for_budget`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_budget: Option<f64>,
}

impl FlexJointLinearizingSpec {
    /// The controller and how its gains were chosen.
    pub fn build_with_design(&self, plant: &dyn Plant) -> Result<(FlexJointLinearizing, super::Design), Error> {
        let fj = plant
            .as_any()
            .downcast_ref::<FlexJoint>()
            .ok_or_else(|| Error::NotApplicable("controller `flexjoint-linearizing` needs a `flexjoint` plant".into()))?;
        fj.validate()?;
        let n = fj.n_links();
        let mut c = FlexJointLinearizing::new(fj.clone(), vec![1.0; 4 * n])?;
        let auto = super::auto_keys_of!(self);
        let d = super::design_gains(self.lambda, self.poles.as_deref(), auto, &c.open_loop_jacobian(), 4 * n, Some(&|s| c.lqr_problem(s)))?;
        c.gains = d.gains.clone();
        if let Some(h) = path_design::check_design_keys(false, None, None, self.regulation, self.horizon, self.torque_budget)? {
            // no horizon and no budget: the horizon of least predicted peak (the
            // backstepping default budget of 200 N m picks horizons that peak at
            // 3e5 N m on the 3-link arm: the prediction is linear, see TorqueModel)
            let h = if self.horizon.is_none() && self.torque_budget.is_none() { Horizon::LeastPeak } else { h };
            c = c.with_path(h)?;
        }
        Ok((c, d))
    }
}

#[typetag::serde(name = "flexjoint-linearizing")]
impl nrfl_core::ControllerSpec for FlexJointLinearizingSpec {
    fn build(&self, plant: &dyn Plant) -> Result<Box<dyn Controller>, Error> {
        Ok(Box::new(self.build_with_design(plant)?.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nrfl_core::{ControllerSpec, Dynamics};

    #[test]
    fn spec_defaults_and_pole_count() {
        let s = FlexJointLinearizingSpec { lambda: Some(1.0), ..Default::default() };
        let plant = FlexJoint::default();
        let c = s.build(&plant).unwrap();
        assert_eq!((c.n_states(), c.n_inputs(), c.coordinates().map_or(0, |k| k.names().len())), (8, 2, 8));
        let poles: Vec<[f64; 2]> = (0..8).map(|i| [-1.0 - i as f64 * 0.1, 0.0]).collect();
        assert!(FlexJointLinearizingSpec { poles: Some(poles), ..Default::default() }.build(&plant).is_ok());
        let short = FlexJointLinearizingSpec { poles: Some(vec![[-1.0, 0.0]; 7]), ..Default::default() };
        assert!(matches!(short.build(&plant), Err(Error::Dimension { .. })));
    }

    /// The default plant has gravity: the rest point holds the springs deflected.
    #[test]
    fn equilibrium_balances_gravity() {
        let c = FlexJointLinearizing::all_poles_at(FlexJoint::default(), 2.0).unwrap();
        let xe = c.equilibrium().unwrap();
        let mut tau = [0.0; 2];
        c.control(0.0, &xe, &Mode::default(), &mut tau);
        let mut xd = vec![0.0; 8];
        Dynamics::<f64>::xdot(&c.plant, 0.0, &xe, &tau, &mut xd);
        // z(xe) = 0 and the torque holds the arm still: residuals at rounding level
        let z = c.linearization(&xe).z;
        assert!(z.iter().all(|v| v.abs() < 1e-9), "{z:?}");
        assert!(xd.iter().all(|v| v.abs() < 1e-9), "{xd:?}");
    }
}
