//! The backstepping paper, section 4: the 2-link flexible-joint robot (22)-(23) stabilized
//! by a nonregular triangulating feedback and integrator backstepping.
//!
//! ## The triangulating feedback
//!
//! With $M_1^{-1} = \begin{bmatrix} d_1 & d_2\\ d_2 & d_3\end{bmatrix}$
//! ($d_1 = 1/(p_1 + p_2\cos^2 q_{1,2})$, $d_2 = 0$, $d_3 = 1/p_3$ here), the
//! partial feedback (24) gives $\ddot q_2 = u$ and (26)
//! $\ddot q_1 = J(q_1,\dot q_1) + M_1^{-1}(K_e q_2 - M_2 u)$ with $J$ of (27).
//! Asking $\ddot q_{1,1} = q_{1,2}$ (28) fixes
//! $$u_2 = \alpha_2 = \frac{1}{d_1 m_{1,2}}\big(J_1 - q_{1,2} + [d_1, d_2]K_e q_2\big)\quad(29),
//! \qquad u_1 = v\quad(30),$$
//! and the torque is (32) **corrected**:
//! $$\tau = -M_2^TM_1^{-1}(C_1\dot q_1 + K_e(q_1 - q_2) + \Gamma_1 + F_1) + K_e(q_2 - q_1) + F_2
//! + (M_3 - M_2^TM_1^{-1}M_2)\begin{bmatrix}0\\ \alpha_2\end{bmatrix} + M_3\begin{bmatrix}1\\0\end{bmatrix}v,$$
//!   (the paper prints $M_3[0;\ 1]v$, which would drive $\ddot q_{2,2}$ instead of
//!   $\ddot q_{2,1} = v$; its explicit $\tau_1 = k_1 q_{2,1} - k_1 q_{1,1} + p_5 v$ already uses $[1;\ 0]$).
//!   [`torque`] is the explicit form (the printed $\tau_1, \tau_2$, which are
//!   correct); [`torque_generic`] builds the same torque from
//!   [`nrfl_core::mechanics::partial_feedback`].
//!
//! ## The chain (31)/(33), corrected
//!
//! In the chain coordinates $\xi = (q_{1,1}, \dot q_{1,1}, q_{1,2}, \dot q_{1,2}, q_{2,2}, \dot q_{2,2}, q_{2,1}, \dot q_{2,1})$:
//! $$\ddot q_{1,1} = q_{1,2},\quad \ddot q_{1,2} = \rho_1 + \eta_1 q_{2,2},\quad
//! \ddot q_{2,2} = \rho_2 + \eta_2 q_{2,1},\quad \ddot q_{2,1} = v\quad(31)$$
//! with $\rho_1 = J_2 + \frac{d_2}{d_1}(q_{1,2} - J_1)$,
//! $\eta_1 = k_2\big(d_3 - \frac{d_2^2}{d_1}\big) = k_2/p_3$ (the printed (31) lacks the
//! factor $k_2$), $\rho_2 = \frac{1}{d_1 m_{1,2}}(J_1 - q_{1,2} + d_2 k_2 q_{2,2})$,
//! $\eta_2 = k_1/m_{1,2}$; explicitly (33), which is correct as printed:
//! $$\rho_1 = -\tfrac{1}{2p_3}(p_2\dot q_{1,1}^2\sin 2q_{1,2} + 2k_2q_{1,2} + 2p_7\cos q_{1,2}),\quad
//! \rho_2 = -\tfrac{1}{p_4}(-p_2\dot q_{1,1}\dot q_{1,2}\sin 2q_{1,2} + k_1 q_{1,1} + q_{1,2}(p_1 + p_2\cos^2 q_{1,2})).$$
//!
//! ## Backstepping (our design: the paper prints no gains)
//!
//! The scenario default is the bandwidth design of [`super::design`]:
//! $\omega = (\eta_1\eta_2)^{1/8} = 3.87$ (Table 1), every scaled coupling $\omega$,
//! $c_j = 2\omega$. Below, the unit scaling ($\omega = 1$) that `c`/`gains` select.
//! The chain is first scaled to unit gains, $\tilde\xi = D\xi$ with
//! $D = \mathrm{diag}(1, 1, 1, 1, \eta_1, \eta_1, \eta_1\eta_2, \eta_1\eta_2)$, $\tilde v = \eta_1\eta_2 v$:
//! $\dot{\tilde\xi}_i = a_i(\tilde\xi_1..\tilde\xi_i) + \tilde\xi_{i+1}$, $\tilde\xi_9 = \tilde v$,
//! $a = (0,0,0,\rho_1,0,\eta_1\rho_2,0,0)$ (strict feedback: $\rho_1, \rho_2$ depend on
//! $\xi_1..\xi_4$ only). Without the scaling the closed loop in $z$ has the
//! skew couplings $\eta_1 = 100$, $\eta_2 = 500$ (Table 1): eigenvalues near
//! $-c \pm 500i$, a stiff, ringing loop with peak torques of ~$10^6$ N m.
//! With gains $c_i > 0$,
//! $$z_i = \tilde\xi_i - \alpha_{i-1},\quad \alpha_0 = 0,\qquad
//! \alpha_i = -a_i + \dot\alpha_{i-1} - c_i z_i - z_{i-1},\qquad \tilde v = \alpha_8,$$
//! give $\dot z_i = -c_i z_i - z_{i-1} + z_{i+1}$ ($z_0 = z_9 = 0$), so
//! $$V = \tfrac12\textstyle\sum_{i=1}^8 z_i^2,\qquad \dot V = -\sum_i c_i z_i^2 \le -2\min_i c_i\,V:$$
//! $z$ decays exponentially at rate $\min c_i$, and $z = 0$ is the equilibrium
//! $q_e = [0, 0, 0, p_7/k_2]$, $\tau_e = [0, p_7]$ (the map $\xi \mapsto z$ is a global
//! triangular diffeomorphism).
//!
//! The derivatives $\dot\alpha_{i-1}$ (up to the 7th time derivative of $\alpha_1$)
//! are computed exactly by Taylor mode: the chain's flow from $\xi$ is expanded
//! to order 7 by Picard iteration on [`Jet`]s (with $\xi_8$ held, which only
//! touches coefficients that $v = \alpha_8$ does not use), and
//! $\dot\alpha_{i-1}(t)$ is the derivative of the series $\alpha_{i-1}(\xi(t))$.

use nrfl_core::mechanics::partial_feedback;
use nrfl_core::trace::Sym;
use nrfl_core::{Batch, Control, Controller, Error, Jet, Mode, Plant, Scalar, Switching};

use crate::compiled::{CompiledLaw, LazyLaw};

use super::design::{self, Horizon, Regulation};
use nrfl_models::FlexJoint2;
use serde::{Deserialize, Serialize};

/// Chain coordinates from the plant state $x = [q_{1,1}, q_{1,2}, q_{2,1}, q_{2,2}, \dot q_{1,1}, \dot q_{1,2}, \dot q_{2,1}, \dot q_{2,2}]$:
/// $\xi = (q_{1,1}, \dot q_{1,1}, q_{1,2}, \dot q_{1,2}, q_{2,2}, \dot q_{2,2}, q_{2,1}, \dot q_{2,1})$ (31).
pub fn chain_state<S: Scalar>(x: &[S]) -> [S; 8] {
    [x[0], x[4], x[1], x[5], x[3], x[7], x[2], x[6]]
}

/// $\eta_1 = k_2(d_3 - d_2^2/d_1) = k_2/p_3$ and $\eta_2 = k_1/m_{1,2} = k_1/p_4$, (31) corrected.
pub fn eta(p: &FlexJoint2) -> (f64, f64) {
    (p.k2 / p.p3, p.k1 / p.p4)
}

/// $\eta_1$ of (31) as printed: $d_3 - d_2^2/d_1 = 1/p_3$ (off by the factor $k_2$).
pub fn eta1_as_printed(p: &FlexJoint2) -> f64 {
    1.0 / p.p3
}

/// $(\rho_1, \rho_2)$ of (31)/(33) at the chain state $\xi$ (they depend on $\xi_1..\xi_4$).
pub fn rho<S: Scalar>(p: &FlexJoint2, xi: &[S]) -> (S, S) {
    let (q11, q11d, q12, q12d) = (xi[0], xi[1], xi[2], xi[3]);
    let (s, c) = q12.sin_cos();
    let s2 = s * c * 2.0;
    let rho1 = -(q11d * q11d * s2 * p.p2 + q12 * (2.0 * p.k2) + c * (2.0 * p.p7)) / (2.0 * p.p3);
    let rho2 = -(-(q11d * q12d * s2) * p.p2 + q11 * p.k1 + q12 * (c * c * p.p2 + p.p1)) / p.p4;
    (rho1, rho2)
}

/// The chain (31)/(33): $\dot\xi$ for input $v$.
pub fn chain_rhs<S: Scalar>(p: &FlexJoint2, xi: &[S], v: S) -> [S; 8] {
    let (r1, r2) = rho(p, xi);
    let (e1, e2) = eta(p);
    [xi[1], xi[2], xi[3], r1 + xi[4] * e1, xi[5], r2 + xi[6] * e2, xi[7], v]
}

/// $u_2 = \alpha_2(q, \dot q)$ of (29) for this robot ($d_2 = 0$):
/// $\alpha_2 = -\big(N_{1,1} + q_{1,2}(p_1 + p_2\cos^2 q_{1,2})\big)/p_4$ with
/// $N_{1,1} = -p_2\dot q_{1,1}\dot q_{1,2}\sin 2q_{1,2} + k_1(q_{1,1} - q_{2,1})$.
pub fn alpha2<S: Scalar>(p: &FlexJoint2, x: &[S]) -> S {
    let (q11, q12, q21) = (x[0], x[1], x[2]);
    let (q11d, q12d) = (x[4], x[5]);
    let (s, c) = q12.sin_cos();
    let n11 = -(q11d * q12d * s * c * 2.0) * p.p2 + (q11 - q21) * p.k1;
    -(n11 + q12 * (c * c * p.p2 + p.p1)) / p.p4
}

/// The torque (32), corrected ($M_3[1;\ 0]v$), in the explicit form printed
/// after Table 1 (correct as printed):
/// $\tau_1 = k_1 q_{2,1} - k_1 q_{1,1} + p_5 v$,
/// $\tau_2 = -\frac{1}{p_4}(p_2p_6q_{1,2}\cos^2q_{1,2} - p_2p_6\dot q_{1,1}\dot q_{1,2}\sin 2q_{1,2} + k_2p_4q_{1,2}
/// + p_6p_1q_{1,2} - k_2p_4q_{2,2} + p_6k_1q_{1,1} - p_6k_1q_{2,1} - p_4^2q_{1,2})$.
pub fn torque<S: Scalar>(p: &FlexJoint2, x: &[S], v: S) -> [S; 2] {
    let (q11, q12, q21, q22) = (x[0], x[1], x[2], x[3]);
    let (q11d, q12d) = (x[4], x[5]);
    let (s, c) = q12.sin_cos();
    let tau1 = (q21 - q11) * p.k1 + v * p.p5;
    let tau2 = -(q12 * c * c * (p.p2 * p.p6) - q11d * q12d * s * c * (2.0 * p.p2 * p.p6) + q12 * (p.k2 * p.p4) + q12 * (p.p6 * p.p1)
        - q22 * (p.k2 * p.p4)
        + q11 * (p.p6 * p.k1)
        - q21 * (p.p6 * p.k1)
        - q12 * (p.p4 * p.p4))
        / p.p4;
    [tau1, tau2]
}

/// The torque of (32) exactly as printed, with $M_3[0;\ 1]v$: errata evidence only.
pub fn torque_32_as_printed(p: &FlexJoint2, x: &[f64], v: f64) -> [f64; 2] {
    let t = torque(p, x, v);
    [t[0] - p.p5 * v, t[1] + p.p6 * v]
}

/// The same torque from the generic partial-feedback form (2)-(3) of
/// [`nrfl_core::mechanics::partial_feedback`]: $u_1 = v$ (30), $u_2$ from
/// $\ddot q_{1,1} = (J u + R)_1 = q_{1,2}$ (28), $\tau = \tau_0 + T u$.
pub fn torque_generic(p: &FlexJoint2, x: &[f64], v: f64) -> Result<[f64; 2], Error> {
    let pf = partial_feedback::<f64, FlexJoint2>(p, &x[..4], &x[4..8])?;
    // row 1 of J u + R = q12: J[0][0] v + J[0][1] u2 + R[0] = q12
    if pf.j[1] == 0.0 {
        return Err(Error::NotApplicable("(29) needs m_{1,2} != 0: q11'' does not depend on u2".into()));
    }
    let u2 = (x[1] - pf.r[0] - pf.j[0] * v) / pf.j[1];
    let mut tau = [0.0; 2];
    pf.torque(&[v, u2], &mut tau);
    Ok(tau)
}

/// The backstepping law $v = \alpha_8$ for the chain (31) of the robot (22),
/// with the torque (32) corrected.
#[derive(Debug, Clone, PartialEq)]
pub struct FlexJoint2Backstepping {
    plant: FlexJoint2,
    /// $c_1..c_8 > 0$.
    gains: [f64; 8],
    /// The step scales $\sigma_j$ ([`design::step_scales`]; $D$ above when `omega` is 1).
    sigma: [f64; 8],
    /// Every scaled coupling ($1$: the unit scaling above).
    omega: f64,
    /// Whether `omega` and the gains come from the bandwidth design.
    bandwidth: bool,
    /// The planned path's horizon rule, if the run tracks one.
    path: Option<Horizon>,
    /// The step-regulation torque law traced to a tape ([`crate::compiled`]) at
    /// its first use; the jet code below is the definition and the fallback.
    compiled: LazyLaw,
}

/// Number of Taylor coefficients: orders 0..=7 (the 7th derivative of $\alpha_1$).
const ORDER: usize = 8;

/// The series of $\dot a$ (to order 6) from that of $a$.
fn derivative_series<S: Scalar>(a: &Jet<S>) -> Jet<S> {
    let mut d = Jet::from_coeffs(&[S::zero(); ORDER]);
    for k in 0..ORDER - 1 {
        d.set_coeff(k, a.coeff(k + 1) * (k + 1) as f64);
    }
    d
}

/// The first-order couplings of (31): $1, 1, 1, \eta_1, 1, \eta_2, 1$.
pub fn step_couplings(p: &FlexJoint2) -> [f64; 7] {
    let (e1, e2) = eta(p);
    [1.0, 1.0, 1.0, e1, 1.0, e2, 1.0]
}

impl FlexJoint2Backstepping {
    /// Checks the gains ($c_i > 0$, finite) and the plant ($m_{1,2} = p_4 \ne 0$, as the paper assumes).
    pub fn new(plant: &FlexJoint2, gains: [f64; 8]) -> Result<Self, Error> {
        Ok(Self::untraced(plant, gains)?.compile())
    }

    /// [`FlexJoint2Backstepping::new`] without tracing the law, for a builder
    /// that changes the gains next ([`FlexJoint2Backstepping::with_bandwidth`]
    /// traces then; a parameter sweep builds one controller per sample).
    fn untraced(plant: &FlexJoint2, gains: [f64; 8]) -> Result<Self, Error> {
        for (i, &c) in gains.iter().enumerate() {
            if !(c.is_finite() && c > 0.0) {
                return Err(Error::invalid(format!("controller.gains[{i}]"), c, "backstepping gains must be positive and finite"));
            }
        }
        if !(plant.p4.is_finite() && plant.p4 != 0.0) {
            return Err(Error::NotApplicable(format!(
                "backstepping needs the link-rotor coupling m12 = plant.p4 != 0 (got {}): with M2 = 0 the robot is regular-feedback linearizable and (29) divides by p4",
                plant.p4
            )));
        }
        let s = design::step_scales(&step_couplings(plant), 1.0);
        let sigma = std::array::from_fn(|i| s[i]);
        Ok(FlexJoint2Backstepping {
            plant: plant.clone(),
            gains,
            sigma,
            omega: 1.0,
            bandwidth: false,
            path: None,
            compiled: LazyLaw::default(),
        })
    }

    /// The bandwidth design of [`design`]: scaled couplings $\omega$ (default
    /// [`design::bandwidth`] of (31): $(\eta_1\eta_2)^{1/8}$), gains $\gamma\omega$.
    pub fn with_bandwidth(mut self, omega: Option<f64>, gamma: f64) -> Result<Self, Error> {
        let a = step_couplings(&self.plant);
        let w = omega.unwrap_or_else(|| design::bandwidth(&a));
        design::check_bandwidth(w, gamma)?;
        let s = design::step_scales(&a, w);
        self.sigma = std::array::from_fn(|i| s[i]);
        self.omega = w;
        self.bandwidth = true;
        self.gains = [gamma * w; 8];
        Ok(self.compile())
    }

    /// Forgets the traced law (the gains changed): [`FlexJoint2Backstepping::compiled`]
    /// traces the step-regulation torque law again at its next use.
    fn compile(mut self) -> Self {
        self.compiled = LazyLaw::default();
        self
    }

    /// The step-regulation torque law $x \mapsto \tau(x, \alpha_8(x))$ ((32) with
    /// $v$ of the recursion above) traced once, at the equilibrium (the tape
    /// holds for every state), at the first call. `None` only if tracing
    /// failed; it does not for this law.
    pub fn compiled(&self) -> Option<&CompiledLaw> {
        self.compiled.get_or_trace(|| CompiledLaw::trace(&self.equilibrium(), |x| self.torque_generic(x).to_vec()))
    }

    /// The step-regulation torque on any scalar, by the jet code.
    fn torque_generic<S: Scalar>(&self, x: &[S]) -> [S; 2] {
        let (_, v) = self.z_and_v_generic(x);
        torque(&self.plant, x, v)
    }

    /// The step-regulation torque by the jet code itself (the definition the
    /// compiled law is checked against).
    pub fn torque_by_jets(&self, x: &[f64]) -> [f64; 2] {
        torque(&self.plant, x, self.z_and_v_generic(x).1)
    }

    /// Track a planned path ([`design`]) from the run's start instead of a step.
    pub fn with_path(mut self, horizon: Horizon) -> Result<Self, Error> {
        self.path = Some(horizon.check()?);
        Ok(self)
    }

    pub fn gains(&self) -> &[f64; 8] {
        &self.gains
    }

    /// The bandwidth $\omega$ (1: the unit scaling).
    pub fn omega(&self) -> f64 {
        self.omega
    }

    /// The chain's flow from $x$ with $\xi_8$ held, as series to order 7
    /// (coefficients of any scalar: `f64`, `Batch`, a tracing scalar).
    fn flow_series<S: Scalar>(&self, x: &[S]) -> [Jet<S>; 8] {
        let p = &self.plant;
        let xi0 = chain_state(x);
        // Picard iteration: after k sweeps, orders <= k of the flow are exact.
        // Sweep s needs the series only to order s (coefficient k of the right-hand
        // side depends on coefficients <= k alone, by the same operations at any
        // length), so it runs on jets cut to s + 1 coefficients: 140 instead of
        // 448 coefficient products, and the same bits. Never shorter than 2: a
        // length-1 jet multiplies as a constant, whose zeros could differ in sign.
        let mut xi: [Jet<S>; 8] = std::array::from_fn(|i| {
            let mut c = [S::zero(); ORDER];
            c[0] = xi0[i];
            Jet::from_coeffs(&c)
        });
        for s in 0..ORDER - 1 {
            let len = (s + 1).max(2);
            let cut: [Jet<S>; 8] = std::array::from_fn(|i| Jet::from_coeffs(&xi[i].coeffs()[..len]));
            let f = chain_rhs(p, &cut, cut[7]);
            for i in 0..7 {
                for k in 0..len {
                    xi[i].set_coeff(k + 1, f[i].coeff(k) / (k + 1) as f64);
                }
            }
        }
        xi
    }

    /// The start's Taylor coefficients $q_{1,1}^{(k)}(t_0)/k!$, $k < 8$.
    pub fn start_taylor(&self, x: &[f64]) -> [f64; 8] {
        let xi = self.flow_series(x);
        std::array::from_fn(|k| xi[0].coeff(k))
    }

    /// The run's start mode: latches the path from the start $x$ at $t_0$ (step regulation: mode 0).
    pub fn start_mode(&self, t0: f64, x: &[f64]) -> Mode {
        let Some(h) = self.path else { return Mode::default() };
        let taylor = self.start_taylor(x);
        let horizon = match h {
            Horizon::Fixed(t) => t,
            Horizon::Budget(b) => {
                // d tau / d v = (p5, 0) ((32): tau_1 = ... + p5 v); v ~ r^(8) / (eta1 eta2)
                let (e1, e2) = eta(&self.plant);
                design::horizon_for_budget(&taylor, 0.0, self.plant.p5.abs() / (e1 * e2).abs(), b)
            }
            Horizon::LeastPeak => design::shortest_horizon_scan(|t| design::predicted_peak_top_derivative(&taylor, 0.0, t), 0.0),
        };
        design::path_mode(t0, horizon, &design::path_coefficients(&taylor, 0.0, horizon))
    }

    /// $z_1..z_8$ and $v = \alpha_8$ at the plant state $x$ (step regulation).
    pub fn z_and_v(&self, x: &[f64]) -> ([f64; 8], f64) {
        self.z_and_v_generic(x)
    }

    /// The step-regulation law of [`Self::z_and_v`] over any coefficient scalar:
    /// the flow series and the $\alpha$ recursion on `Jet<S>`, no branch on a value,
    /// so `S = Batch` evaluates eight states at once (each lane the `f64` law bit
    /// for bit) and a tracing scalar records the law as a straight-line tape.
    pub fn z_and_v_generic<S: Scalar>(&self, x: &[S]) -> ([S; 8], S) {
        let zero = Jet::from_coeffs(&[S::zero(); ORDER]);
        self.alpha_recursion(&self.flow_series(x), zero, zero)
    }

    /// $z_1..z_8$ and $v = \alpha_8$ at time `t` in `mode`: relative to the mode's
    /// planned path $r(t)$ for $q_{1,1}$, if it latched one, else to the rest point.
    pub fn z_and_v_at(&self, t: f64, x: &[f64], mode: &Mode) -> ([f64; 8], f64) {
        let Some((t0, horizon, q)) = design::latched_path(mode, 8) else {
            return self.z_and_v_generic(x);
        };
        let xi = self.flow_series(x);
        let r = design::reference_jet(q, 0.0, t0, horizon, t, ORDER + 1);
        let mut d = Jet::from_coeffs(&[0.0; ORDER]);
        for k in 0..ORDER {
            d.set_coeff(k, r.coeff(k + 1) * (k + 1) as f64);
        }
        let alpha = Jet::from_coeffs(&r.coeffs()[..ORDER.min(r.len())]);
        self.alpha_recursion(&xi, alpha, d)
    }

    /// The recursion $z_i = \tilde\xi_i - \alpha_{i-1}$,
    /// $\alpha_i = (-a_i + \dot\alpha_{i-1} - c_i z_i - \omega z_{i-1})/\omega$ on the flow
    /// series `xi`, from $\alpha_0$ and $\dot\alpha_0$ (zero, or the planned path and its rate).
    fn alpha_recursion<S: Scalar>(&self, xi: &[Jet<S>; 8], alpha0: Jet<S>, alpha0_dot: Jet<S>) -> ([S; 8], S) {
        let p = &self.plant;
        let (r1, r2) = rho(p, xi);
        let sg = self.sigma;
        let xs: [Jet<S>; 8] = std::array::from_fn(|i| xi[i] * sg[i]);
        let zero = Jet::from_coeffs(&[S::zero(); ORDER]);
        let f = [zero, zero, zero, r1 * sg[3], zero, r2 * sg[5], zero, zero];
        let w = self.omega;
        let mut z = [zero; 8];
        let mut alpha_prev = alpha0;
        for i in 0..8 {
            z[i] = xs[i] - alpha_prev;
            let da = if i == 0 { alpha0_dot } else { derivative_series(&alpha_prev) };
            let mut next = -f[i] + da - z[i] * self.gains[i];
            if i > 0 {
                next -= z[i - 1] * w;
            }
            // the scaled couplings are w, the last sigma_8 (v unscaled)
            alpha_prev = next / if i < 7 { w } else { sg[7] };
        }
        (std::array::from_fn(|i| z[i].coeff(0)), alpha_prev.coeff(0))
    }

    /// The backstepping coordinates $z = (z_1..z_8)$ at the plant state $x$.
    pub fn z(&self, x: &[f64]) -> [f64; 8] {
        self.z_and_v(x).0
    }

    /// The chain input $v = \alpha_8(\xi)$.
    pub fn v(&self, x: &[f64]) -> f64 {
        self.z_and_v(x).1
    }

    /// The Lyapunov function $V(x) = \frac12\sum_i z_i^2$: along the closed loop
    /// $\dot V = -\sum_i c_i z_i^2 \le -2\min_i c_i\, V$.
    pub fn lyapunov(&self, x: &[f64]) -> f64 {
        0.5 * self.z(x).iter().map(|z| z * z).sum::<f64>()
    }

    /// $\dot V = -\sum_i c_i z_i^2$ at $x$ (the closed-loop derivative, for checks).
    pub fn lyapunov_rate(&self, x: &[f64]) -> f64 {
        -self.z(x).iter().zip(&self.gains).map(|(z, c)| c * z * z).sum::<f64>()
    }

    /// The equilibrium $q_e = [0, 0, 0, p_7/k_2]$ (and $\dot q = 0$) as a plant state.
    pub fn equilibrium(&self) -> [f64; 8] {
        [0.0, 0.0, 0.0, self.plant.p7 / self.plant.k2, 0.0, 0.0, 0.0, 0.0]
    }
}

impl Control<f64> for FlexJoint2Backstepping {
    fn control(&self, t: f64, x: &[f64], mode: &Mode, u: &mut [f64]) {
        match self.compiled() {
            Some(law) if mode.id != design::MODE_PATH => law.eval(x, &mut u[..2]),
            _ => {
                let v = self.z_and_v_at(t, x, mode).1;
                u[..2].copy_from_slice(&torque(&self.plant, x, v));
            }
        }
    }
}

/// The step-regulation law on symbols: what [`FlexJoint2Backstepping::compiled`]
/// traces, for a sweep to trace it with the plant ([`Controller::on_symbols`]).
impl Control<Sym> for FlexJoint2Backstepping {
    fn control(&self, _t: f64, x: &[Sym], _mode: &Mode, u: &mut [Sym]) {
        u[..2].copy_from_slice(&self.torque_generic(x));
    }
}

/// The compiled step law on lanes ([`Controller::on_lanes`] offers it only without a path).
impl Control<Batch> for FlexJoint2Backstepping {
    fn control(&self, _t: f64, x: &[Batch], _mode: &Mode, u: &mut [Batch]) {
        match self.compiled() {
            Some(law) => law.eval_lanes(x, &mut u[..2]),
            None => u.fill(Batch::splat(f64::NAN)),
        }
    }
}

impl Controller for FlexJoint2Backstepping {
    fn n_states(&self) -> usize {
        8
    }
    fn equilibrium(&self) -> Option<Vec<f64>> {
        Some(FlexJoint2Backstepping::equilibrium(self).to_vec())
    }
    fn n_inputs(&self) -> usize {
        2
    }
    fn coordinates(&self) -> Option<&dyn nrfl_core::Coordinates> {
        Some(self)
    }
    fn switching(&self) -> Option<&dyn Switching> {
        self.path.as_ref().map(|_| self as &dyn Switching)
    }
    /// The compiled step law, time-invariant and branch-free: sweeps batch it.
    fn on_lanes(&self) -> Option<&dyn Control<Batch>> {
        (self.path.is_none() && self.compiled().is_some()).then_some(self as &dyn Control<Batch>)
    }
    /// The compiled step law (inputs: the state), without a path.
    fn straight_line(&self) -> Option<nrfl_core::StraightLine<'_>> {
        let law = self.compiled().filter(|_| self.path.is_none())?;
        Some(nrfl_core::StraightLine { tape: law.tape(), fixed: &[] })
    }
    /// The jet code on symbols (the code the compiled law is traced from), without a path.
    fn on_symbols(&self) -> Option<&dyn Control<Sym>> {
        self.path.is_none().then_some(self as &dyn Control<Sym>)
    }
    /// Every scaled coupling of the error dynamics is $\omega$ ([`design::error_poles`]).
    fn gain_design(&self) -> Option<nrfl_core::design::GainDesign> {
        design::gain_design(self.bandwidth.then_some(self.omega), &self.gains, &[self.omega; 7])
    }
}

design::path_switching!(for FlexJoint2Backstepping);

impl nrfl_core::Coordinates for FlexJoint2Backstepping {
    fn names(&self) -> Vec<String> {
        let mut n: Vec<String> = (1..=8).map(|i| format!("z{i}")).collect();
        n.push("V".into());
        n
    }
    fn transform(&self, x: &[f64], out: &mut [f64]) {
        let z = self.z(x);
        out[..8].copy_from_slice(&z);
        out[8] = 0.5 * z.iter().map(|z| z * z).sum::<f64>();
    }
}

/// The former default gain $c$ of every step (unit couplings; now `c = 4`). From $q(0) = [0, \pi/4, 0, \pi/8]$,
/// $\dot q(0) = 0$ (Table 1; `tests/tests/seed002_backstepping.rs`): $c = 4$ peaks at
/// $|\tau_1| \approx 13$, $|\tau_2| \approx 120$ N m (gravity alone needs $p_7 = 50$),
/// with $|q_{1,1}| \le 0.27$ rad, and is within $10^{-3}$ of $q_e$ after ~5 s;
/// $c = 3$: 10 / 154 N m; $c = 2$: the $z$-energy rotates into $z_1 = q_{1,1}$ before it
/// decays ($|q_{1,1}|$ up to 17 rad, ~$10^4$ N m); $c \le 1.5$ leaves any sensible domain.
pub const DEFAULT_GAIN: f64 = 4.0;

/// Scenario form: `type = "backstepping"`, only for `flexjoint2` plants.
///
/// - Default (no `c`, no `gains`): the bandwidth design of [`design`] (`omega`,
///   default $(\eta_1\eta_2)^{1/8}$; `gamma`, default [`design::DEFAULT_GAMMA`]), step regulation.
/// - `gains = [c1, ..., c8]` or one `c` for all ([`DEFAULT_GAIN`] was the former
///   default): unit couplings as above.
/// - Either with `regulation = "path"`: track a planned path for $q_{1,1}$ with
///   horizon `horizon` seconds or the shortest whose predicted feedforward stays
///   within `torque_budget` (default [`design::DEFAULT_TORQUE_BUDGET`] N m).
///   Opt-in: measured, it does not beat the step on spring-loaded starts (see [`design`]).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BacksteppingSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub omega: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gamma: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub regulation: Option<Regulation>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torque_budget: Option<f64>,
}

impl BacksteppingSpec {
    /// The gains given by `gains` or `c` (`None`: the bandwidth design).
    pub fn gains(&self) -> Result<Option<[f64; 8]>, Error> {
        match (&self.gains, self.c) {
            (Some(_), Some(_)) => Err(Error::invalid("controller.c", self.c.unwrap_or_default(), "give either `gains` or `c`, not both")),
            (Some(g), None) => {
                let g: [f64; 8] =
                    g.as_slice().try_into().map_err(|_| Error::Dimension { key: "controller.gains".into(), expected: 8, got: g.len() })?;
                Ok(Some(g))
            }
            (None, Some(c)) => {
                if !(c.is_finite() && c > 0.0) {
                    return Err(Error::invalid("controller.c", c, "the backstepping gain must be positive and finite"));
                }
                Ok(Some([c; 8]))
            }
            (None, None) => Ok(None),
        }
    }

    /// The controller for `robot`.
    pub fn build_for(&self, robot: &FlexJoint2) -> Result<FlexJoint2Backstepping, Error> {
        let given = self.gains()?;
        let bandwidth = given.is_none();
        let path = design::check_design_keys(!bandwidth, self.omega, self.gamma, self.regulation, self.horizon, self.torque_budget)?;
        let c = FlexJoint2Backstepping::untraced(robot, given.unwrap_or([1.0; 8]))?;
        // traced once, with the final gains
        let mut c = if bandwidth { c.with_bandwidth(self.omega, self.gamma.unwrap_or(design::DEFAULT_GAMMA))? } else { c.compile() };
        if let Some(h) = path {
            c = c.with_path(h)?;
        }
        Ok(c)
    }
}

#[typetag::serde(name = "backstepping")]
impl nrfl_core::ControllerSpec for BacksteppingSpec {
    fn build(&self, plant: &dyn Plant) -> Result<Box<dyn Controller>, Error> {
        let robot = plant.as_any().downcast_ref::<FlexJoint2>().ok_or_else(|| {
            Error::NotApplicable(
                "the `backstepping` controller is built for the 2-link flexible-joint robot of the backstepping paper only (`plant.type = \"flexjoint2\"`)"
                    .into(),
            )
        })?;
        Ok(Box::new(self.build_for(robot)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nrfl_core::{Batch, LANES, Lanes};

    /// xorshift64, uniform in [-1, 1).
    fn pseudo(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }

    /// The step law on `Jet<Batch>` coefficients is the `f64` law in every lane,
    /// bit for bit ($z$ and $v$), for the unit and the bandwidth designs, at states
    /// spread over the seed002 box (angles up to 1 rad, rates up to 2 rad/s) and
    /// at the equilibrium (where $z = 0$ and $v$ is rounding-sized).
    #[test]
    fn batched_law_is_the_f64_law_lane_by_lane() {
        let plant = FlexJoint2::default();
        let unit = FlexJoint2Backstepping::new(&plant, [DEFAULT_GAIN; 8]).unwrap();
        let bandwidth = unit.clone().with_bandwidth(None, design::DEFAULT_GAMMA).unwrap();
        let mut seed = 0x2545_F491_4F6C_DD1Du64;
        for c in [&unit, &bandwidth] {
            for round in 0..8 {
                let states: [[f64; 8]; LANES] = std::array::from_fn(|l| {
                    if round == 0 && l == 0 {
                        return c.equilibrium();
                    }
                    std::array::from_fn(|i| if i < 4 { 1.0 } else { 2.0 } * pseudo(&mut seed))
                });
                let x: [Batch; 8] = std::array::from_fn(|i| Lanes(std::array::from_fn(|l| states[l][i])));
                let (z, v) = c.z_and_v_generic(&x);
                for (l, s) in states.iter().enumerate() {
                    let (zf, vf) = c.z_and_v(s);
                    assert!(vf.is_finite(), "v({s:?}) = {vf}");
                    assert_eq!(v.0[l].to_bits(), vf.to_bits(), "lane {l}: v = {} vs {vf}", v.0[l]);
                    for i in 0..8 {
                        assert_eq!(z[i].0[l].to_bits(), zf[i].to_bits(), "lane {l}: z{} = {} vs {}", i + 1, z[i].0[l], zf[i]);
                    }
                }
            }
        }
    }

    /// The compiled law (the tape traced from the jet code) gives the jet code's
    /// torques, `==` (the tape performs the same `f64` operations on the same
    /// operands; only signs of zeros may differ, which `==` identifies), on
    /// `f64` and on lanes, for the unit and bandwidth designs and a stiffer
    /// robot, over the seed002 box and at the equilibrium; and the tape is
    /// shorter than the jet arithmetic it replaces by merging and eliminating.
    #[test]
    fn compiled_law_is_the_jet_law() {
        let stiff = FlexJoint2 { k1: 400.0, k2: 150.0, ..FlexJoint2::default() };
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        for plant in [FlexJoint2::default(), stiff] {
            let unit = FlexJoint2Backstepping::new(&plant, [DEFAULT_GAIN; 8]).unwrap();
            let bandwidth = unit.clone().with_bandwidth(None, design::DEFAULT_GAMMA).unwrap();
            for c in [&unit, &bandwidth] {
                let law = c.compiled().expect("the step law is straight-line code: it traces");
                assert_eq!((law.n_inputs(), law.n_outputs()), (8, 2));
                println!("omega = {}: {}", c.omega(), law.stats());
                // every sin_cos of the jet code acts on a series of q12: the tape keeps one
                assert_eq!(law.stats().count("sin_cos") + law.stats().count("sin") + law.stats().count("cos"), 1, "{}", law.stats());
                for round in 0..40 {
                    let states: [[f64; 8]; LANES] = std::array::from_fn(|l| {
                        if round == 0 && l == 0 {
                            return c.equilibrium();
                        }
                        std::array::from_fn(|i| if i < 4 { 3.0 } else { 2.0 } * pseudo(&mut seed))
                    });
                    let x: [Batch; 8] = std::array::from_fn(|i| Lanes(std::array::from_fn(|l| states[l][i])));
                    let mut ul = [Batch::splat(0.0); 2];
                    c.control(f64::NAN, &x, &Mode::default(), &mut ul);
                    for (l, s) in states.iter().enumerate() {
                        let jets = c.torque_by_jets(s);
                        let mut u = [0.0; 2];
                        Control::<f64>::control(c, 0.0, s, &Mode::default(), &mut u);
                        assert!(jets.iter().all(|t| t.is_finite()), "{s:?}: {jets:?}");
                        assert_eq!(u, jets, "state {s:?}");
                        assert_eq!([ul[0].0[l], ul[1].0[l]], jets, "lane {l}, state {s:?}");
                    }
                }
            }
        }
    }
}
