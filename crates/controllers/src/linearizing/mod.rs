//! Nonregular feedback linearizing controllers.
//!
//! - [`chained`]: the second-order chained system (16), the chained-form paper's section 3, (17)-(25);
//! - [`high_order`]: high-order chained systems (14), the chained-form paper's section 4, (28)-(29),
//!   with the coordinates computed by the Lie-derivative engine;
//! - [`cascade`]: the linearization paper's Theorem 1 / Remark 1 for any cascade (4) in the class;
//! - [`flexjoint`]: the n-link flexible-joint robot, the linearization paper's section 3, (20)-(27).

pub mod cascade;
pub mod chained;
pub mod flexjoint;
pub mod high_order;

use nrfl_core::design::{LqrProblem, PoleRule, eigenvalues, place_from_spectrum};
use nrfl_core::hurwitz::{gains_all_at, gains_from_poles};
use nrfl_core::jet::factorial;
use nrfl_core::lie::{MAX_ORDER, flow_jets_of};
use nrfl_core::{Error, Jet, Scalar};

/// The scenario default `lambda = 1` (all poles at -1) of the linearizing specs.
pub(crate) fn default_lambda() -> f64 {
    1.0
}

/// The gains of $v = -Lz$ for relative degree `r` from a spec's `poles`
/// (`[re, im]` pairs, exactly `r` of them) or else all poles at $-$`lambda`.
pub(crate) fn spec_gains(lambda: f64, poles: Option<&[[f64; 2]]>, r: usize) -> Result<Vec<f64>, Error> {
    match poles {
        Some(p) => {
            if p.len() != r {
                return Err(Error::Dimension { key: "controller.poles".into(), expected: r, got: p.len() });
            }
            gains_from_poles(&p.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>())
                .map_err(|e| Error::invalid("controller.poles", format!("{p:?}"), e.to_string()))
        }
        None => gains_all_at(lambda, r).map_err(|e| Error::invalid("controller.lambda", lambda, e.to_string())),
    }
}

/// How the gains of $v = -Lz$ were chosen (`design_gains`), for `nrfl check`
/// and for tests that compare the closed loop's linearization with the design.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    /// `"auto (...)"`, `"lambda = ..."` or `"poles"`.
    pub rule: String,
    /// The spectrum of the field $X$ ($u_1 = 0$) linearized at the equilibrium:
    /// the open-loop characteristic polynomial the chain starts from.
    pub spectrum: Vec<(f64, f64)>,
    /// The closed-loop poles (roots of $s^r + l_r s^{r-1} + \dots + l_1$).
    pub poles: Vec<(f64, f64)>,
    /// $l_1..l_r$.
    pub gains: Vec<f64>,
}

/// The rule of the automatic design (scenario key `design`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AutoRule {
    /// The poles from the spectrum of $X$, mirrored and damped ([`place_from_spectrum`]).
    #[default]
    Spectrum,
    /// The poles of the linear-quadratic regulator of $u_1$ with Bryson weights
    /// on the angles, rates and motor torques ([`LqrScales`]).
    Lqr,
}

/// Bryson's rule for [`AutoRule::Lqr`]: the cost
/// $$J = \int_0^\infty e^{2\alpha t}\Big(\sum_i \frac{\delta q_i^2}{q_{\max}^2} + \sum_i \frac{\dot q_i^2}{\dot q_{\max}^2} + \sum_k \frac{\tau_k^2}{\tau_{\max}^2}\Big)dt$$
/// of the closed loop linearized at rest, with $u_2..u_n$ from the backward
/// solution and $u_1$ the free input, so the motor torques $\tau = Cx + Du_1$
/// (all of them, not only the one $u_1$ drives) are what the design trades
/// against the state. Each term costs 1 at its scale: one radian, one radian
/// per second and one newton metre weigh the same by default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LqrScales {
    /// $q_{\max}$, rad (links and motors).
    pub angle: f64,
    /// $\dot q_{\max}$, rad/s.
    pub rate: f64,
    /// $\tau_{\max}$, N m.
    pub torque: f64,
    /// $\alpha$, 1/s: every pole lies left of $-\alpha$.
    pub alpha: f64,
}

/// The default LQR scales (see [`AutoRule::Lqr`] and `docs/pole-design.md` for the measurements behind them).
pub const DEFAULT_LQR_SCALES: LqrScales = LqrScales { angle: 1.0, rate: 1.0, torque: 1.0, alpha: 0.5 };

/// The scenario keys of the automatic design, shared by the linearizing specs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AutoKeys {
    /// `design`: the rule (default [`AutoRule::Spectrum`]).
    pub rule: Option<AutoRule>,
    /// $\zeta$ of [`nrfl_core::design::place_from_spectrum`] (default 0).
    pub damping: Option<f64>,
    /// $\sigma_{\min}$ in 1/s (default 2); with `design = "lqr"` the degree of stability $\alpha$ (default 0.5).
    pub min_decay: Option<f64>,
    /// [`LqrScales::angle`], [`LqrScales::rate`], [`LqrScales::torque`].
    pub angle_scale: Option<f64>,
    pub rate_scale: Option<f64>,
    pub torque_scale: Option<f64>,
}

/// The [`AutoKeys`] of a linearizing spec's fields of the same names (`design`,
/// `damping`, `min_decay`, `angle_scale`, `rate_scale`, `torque_scale`). The specs
/// declare the fields themselves: serde's `flatten` does not work with
/// `deny_unknown_fields`, which the scenario files need.
macro_rules! auto_keys_of {
    ($spec:expr) => {
        $crate::linearizing::AutoKeys {
            rule: $spec.design,
            damping: $spec.damping,
            min_decay: $spec.min_decay,
            angle_scale: $spec.angle_scale,
            rate_scale: $spec.rate_scale,
            torque_scale: $spec.torque_scale,
        }
    };
}
pub(crate) use auto_keys_of;

impl AutoKeys {
    /// The keys that are set, by their scenario names.
    fn set_keys(&self) -> Vec<&'static str> {
        let set = [
            ("design", self.rule.is_some()),
            ("damping", self.damping.is_some()),
            ("min_decay", self.min_decay.is_some()),
            ("angle_scale", self.angle_scale.is_some()),
            ("rate_scale", self.rate_scale.is_some()),
            ("torque_scale", self.torque_scale.is_some()),
        ];
        set.iter().filter(|k| k.1).map(|k| k.0).collect()
    }

    /// The LQR scales, defaults filled in, each checked positive and finite.
    pub fn lqr_scales(&self) -> Result<LqrScales, Error> {
        let d = DEFAULT_LQR_SCALES;
        let s = LqrScales {
            angle: self.angle_scale.unwrap_or(d.angle),
            rate: self.rate_scale.unwrap_or(d.rate),
            torque: self.torque_scale.unwrap_or(d.torque),
            alpha: self.min_decay.unwrap_or(d.alpha),
        };
        for (key, v) in [("angle_scale", s.angle), ("rate_scale", s.rate), ("torque_scale", s.torque)] {
            // the weight is 1/scale^2: it must be a finite, nonzero f64 too
            let w = 1.0 / (v * v);
            if !(v > 0.0 && v.is_finite() && w.is_finite() && w > 0.0) {
                return Err(Error::invalid(
                    format!("controller.{key}"),
                    format!("{v:e}"),
                    "must be positive, between about 1e-150 and 1e150",
                ));
            }
        }
        if !(s.alpha >= 0.0 && s.alpha.is_finite()) {
            return Err(Error::invalid("controller.min_decay", s.alpha, "the LQR's degree of stability must be >= 0 and finite"));
        }
        Ok(s)
    }
}

/// The gains from a spec: `poles` as given, `lambda` (all at $-\lambda$), or,
/// when neither is given, the automatic rule of `auto` on the open-loop $X$
/// linearized at the equilibrium (row-major Jacobian `a`, $r \times r$): the spectrum
/// rule of [`nrfl_core::design`], or the LQR of `lqr` (the controller's
/// [`LqrProblem`] for the given scales; `None` where it offers none). The
/// automatic keys only go with the automatic rule.
pub(crate) fn design_gains(
    lambda: Option<f64>,
    poles: Option<&[[f64; 2]]>,
    auto: AutoKeys,
    a: &[f64],
    r: usize,
    lqr: Option<&dyn Fn(&LqrScales) -> LqrProblem>,
) -> Result<Design, Error> {
    let spectrum = eigenvalues(a, r).map_err(|e| Error::NotApplicable(format!("the linearization at the equilibrium: {e}")))?;
    let manual = lambda.is_some() || poles.is_some();
    if lambda.is_some() && poles.is_some() {
        return Err(Error::invalid("controller.lambda", lambda.unwrap_or(0.0), "give `lambda` or `poles`, not both"));
    }
    if let (true, [first, ..]) = (manual, auto.set_keys().as_slice()) {
        return Err(Error::invalid(
            format!("controller.{first}"),
            auto.set_keys().join(", "),
            "`design`, `damping`, `min_decay` and the LQR scales set the automatic design; they do not go with `lambda` or `poles`",
        ));
    }
    let rule = auto.rule.unwrap_or_default();
    if rule == AutoRule::Spectrum && (auto.angle_scale.is_some() || auto.rate_scale.is_some() || auto.torque_scale.is_some()) {
        return Err(Error::invalid(
            "controller.torque_scale",
            format!("{:?}", (auto.angle_scale, auto.rate_scale, auto.torque_scale)),
            "`angle_scale`, `rate_scale` and `torque_scale` are the weights of `design = \"lqr\"`",
        ));
    }
    let (rule, placed) = match (lambda, poles) {
        (_, Some(p)) => ("poles".to_string(), p.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>()),
        (Some(l), None) => (format!("lambda = {l}"), vec![(-l, 0.0); r]),
        (None, None) if rule == AutoRule::Lqr => {
            if auto.damping.is_some() {
                return Err(Error::invalid(
                    "controller.damping",
                    auto.damping.unwrap_or(0.0),
                    "`damping` is a key of the spectrum rule, not of `design = \"lqr\"`",
                ));
            }
            let Some(problem) = lqr else {
                return Err(Error::NotApplicable("this controller offers no `design = \"lqr\"`".into()));
            };
            let s = auto.lqr_scales()?;
            let poles = problem(&s)
                .closed_loop_poles(s.alpha)
                .map_err(|e| Error::NotApplicable(format!("the LQR design at the equilibrium: {e}")))?;
            (
                format!(
                    "auto lqr (Bryson weights: angles 1/({} rad)^2, rates 1/({} rad/s)^2, torques 1/({} N m)^2; degree of stability {} 1/s)",
                    s.angle, s.rate, s.torque, s.alpha
                ),
                poles,
            )
        }
        (None, None) => {
            let d = PoleRule::default();
            let rule = PoleRule { damping: auto.damping.unwrap_or(d.damping), min_decay: auto.min_decay.unwrap_or(d.min_decay) };
            rule.validate()
                .map_err(|e| Error::invalid("controller.damping/min_decay", format!("{:?}", (rule.damping, rule.min_decay)), e))?;
            (
                format!("auto (spectrum of X at rest: mirrored, damping >= {}, decay >= {} 1/s)", rule.damping, rule.min_decay),
                place_from_spectrum(&spectrum, &rule),
            )
        }
    };
    let gains = match (lambda, poles) {
        (Some(l), None) => spec_gains(l, None, r)?,
        _ => spec_gains(1.0, Some(&placed.iter().map(|p| [p.0, p.1]).collect::<Vec<_>>()), r)?,
    };
    Ok(Design { rule, spectrum, poles: placed, gains })
}

/// Checks that relative degree `r` fits the Lie engine and that `gains` are `r` finite numbers.
pub(crate) fn check_gains(gains: &[f64], r: usize) -> Result<(), Error> {
    if r > MAX_ORDER {
        return Err(Error::NotApplicable(format!(
            "relative degree {r} exceeds the Lie-derivative engine's maximum order {MAX_ORDER} (n <= 4 links)"
        )));
    }
    if gains.len() != r {
        return Err(Error::Dimension { key: "controller.poles".into(), expected: r, got: gains.len() });
    }
    match gains.iter().enumerate().find(|(_, g)| !g.is_finite()) {
        Some((i, g)) => Err(Error::invalid(format!("controller.gains[{i}]"), g, "must be finite")),
        None => Ok(()),
    }
}

/// The output derivatives and the decoupling coefficient at one state.
#[derive(Debug, Clone, PartialEq)]
pub struct Linearization {
    /// $z = [h, L_X h, \dots, L_X^{r-1} h]$ (the linearization paper's (11), (22)).
    pub z: Vec<f64>,
    /// $L_X^{r} h$.
    pub lf_r: f64,
    /// $\gamma_1 = L_{g_1} L_X^{r-1} h$: how $u_1$ enters $h^{(r)}$.
    pub gamma1: f64,
}

/// $z$, $L_X^r h$ and $\gamma_1$ for $h$ = the first state, relative degree `r`,
/// by the Taylor-mode engine: the flow of `field(w, u1)` from `w` expanded to
/// order `r` twice, with $u_1 = 0$ and $u_1 = 1$ (the $r$-th coefficient is affine
/// in $u_1$, the others do not see it). NaN everywhere if the flow fails.
pub(crate) fn linearization_of(field: impl Fn(&[Jet], Jet, &mut [Jet]), w: &[f64], r: usize) -> Linearization {
    let (z, lf_r, gamma1) = linearization_terms(field, w, r);
    Linearization { z, lf_r, gamma1 }
}

/// $z$, $L_X^r h$, $\gamma_1$ of [`linearization_of`] over any coefficient
/// scalar (the tracing scalar records the law; no branch on a value).
pub(crate) fn linearization_terms<S: Scalar>(field: impl Fn(&[Jet<S>], Jet<S>, &mut [Jet<S>]), w: &[S], r: usize) -> (Vec<S>, S, S) {
    let run = |u1: f64| -> Option<Jet<S>> {
        let f = |wj: &[Jet<S>], out: &mut [Jet<S>]| field(wj, Jet::constant(S::cst(u1)), out);
        flow_jets_of(&f, w, r).ok().map(|ws| ws[0])
    };
    match (run(0.0), run(1.0)) {
        (Some(h0), Some(h1)) => {
            ((0..r).map(|k| h0.coeff(k) * factorial(k)).collect(), h0.coeff(r) * factorial(r), (h1.coeff(r) - h0.coeff(r)) * factorial(r))
        }
        _ => (vec![S::cst(f64::NAN); r], S::cst(f64::NAN), S::cst(f64::NAN)),
    }
}

/// The torque of a linearizing controller linearized at rest, as a function of
/// its coordinates and chain input: with $z = \Phi(x)$ and the torque
/// $\tau(x, v)$ (affine in $v$),
/// $$\tau \approx \tau_e + G\,(z - z_e) + g_v\,v,\qquad G = \frac{\partial\tau}{\partial x}\Big(\frac{\partial\Phi}{\partial x}\Big)^{-1},\quad g_v = \frac{\partial\tau}{\partial v},$$
/// all at rest. Along a planned path $z = (r, \dot r, \dots, r^{(r-1)})$ and
/// $v = r^{(r)}$, so this predicts the whole torque, the drift $L_X^r h$ included
/// (the backstepping rule, [`crate::backstepping::design::horizon_for_budget`], uses
/// $g_v$ alone).
#[derive(Debug, Clone, PartialEq)]
pub struct TorqueModel {
    pub tau_e: Vec<f64>,
    pub z_e: Vec<f64>,
    /// $G$, row-major $m \times r$.
    pub g: Vec<f64>,
    pub g_v: Vec<f64>,
}

impl TorqueModel {
    /// By five-point central differences in $x$ at the rest point `xe` (step
    /// `FD_STEP`) and a central difference in $v$ (exact: $\tau$ is affine in $v$);
    /// `m` inputs, `tau(x, v, out)`, `phi(x, z)` with $r$ = `xe.len()` coordinates.
    pub fn at_rest(xe: &[f64], m: usize, tau: impl Fn(&[f64], f64, &mut [f64]), phi: impl Fn(&[f64], &mut [f64])) -> Self {
        let r = xe.len();
        let jx = five_point_jacobian(|x: &[f64], out: &mut [f64]| tau(x, 0.0, out), xe, m);
        let t = five_point_jacobian(&phi, xe, r);
        let mut tau_e = vec![0.0; m];
        tau(xe, 0.0, &mut tau_e);
        let (mut tp, mut tm) = (vec![0.0; m], vec![0.0; m]);
        tau(xe, 1.0, &mut tp);
        tau(xe, -1.0, &mut tm);
        let g_v = tp.iter().zip(&tm).map(|(a, b)| 0.5 * (a - b)).collect();
        let mut z_e = vec![0.0; r];
        phi(xe, &mut z_e);
        // G = Jx T^-1, row by row: T^T g_i = (Jx)_i
        let mut tt = vec![0.0; r * r];
        for i in 0..r {
            for j in 0..r {
                tt[i * r + j] = t[j * r + i];
            }
        }
        let mut g = vec![f64::NAN; m * r];
        for i in 0..m {
            let (mut a, mut b) = (tt.clone(), jx[i * r..(i + 1) * r].to_vec());
            if nrfl_core::linalg::solve_in_place(&mut a, &mut b) {
                g[i * r..(i + 1) * r].copy_from_slice(&b);
            }
        }
        TorqueModel { tau_e, z_e, g, g_v }
    }

    /// The predicted torque for coordinates `z` and chain input `v`.
    pub fn torque(&self, z: &[f64], v: f64, out: &mut [f64]) {
        let r = self.z_e.len();
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.tau_e[i] + self.g_v[i] * v + (0..r).map(|j| self.g[i * r + j] * (z[j] - self.z_e[j])).sum::<f64>();
        }
    }

    /// The predicted peak $\lVert\tau\rVert_\infty$ along the planned path from
    /// the start's Taylor coefficients `taylor` ($h^{(k)}(t_0)/k!$) to `rest` over
    /// `horizon` (65 points of $[0, T]$).
    pub fn peak_on_path(&self, taylor: &[f64], rest: f64, horizon: f64) -> f64 {
        use crate::backstepping::design::{path_coefficients, reference_jet};
        let r = taylor.len();
        let q = path_coefficients(taylor, rest, horizon);
        let (mut z, mut tau) = (vec![0.0; r], vec![0.0; self.tau_e.len()]);
        let mut peak = 0.0f64;
        for i in 0..=64 {
            let t = horizon * i as f64 / 64.0 * (1.0 - 1e-12);
            let j = reference_jet(&q, rest, 0.0, horizon, t, r + 1);
            for (k, zk) in z.iter_mut().enumerate() {
                *zk = j.derivative(k);
            }
            self.torque(&z, j.derivative(r), &mut tau);
            peak = tau.iter().fold(peak, |p, v| if v.is_nan() { f64::INFINITY } else { p.max(v.abs()) });
        }
        peak
    }

    /// The shortest horizon whose predicted peak torque along the path stays
    /// within `budget` (the horizon of least predicted peak if none does):
    /// [`crate::backstepping::design::shortest_horizon_scan`], since the
    /// prediction is U-shaped in $T$.
    pub fn horizon_for_budget(&self, taylor: &[f64], rest: f64, budget: f64) -> f64 {
        crate::backstepping::design::shortest_horizon_scan(|t| self.peak_on_path(taylor, rest, t), budget)
    }
}

/// What the linearized closed loop predicts from a start ([`predict`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// The eigenvalues of the closed loop linearized at rest, by central
    /// differences of the plant under the controller's torque (a second route
    /// to the design: they should be [`Design::poles`]).
    pub achieved: Vec<(f64, f64)>,
    /// [`nrfl_core::design::spectrum_distance`] from the designed poles to `achieved`.
    pub mismatch: f64,
    /// $\max_t \lVert x(t)\rVert_\infty$ of the linearized closed loop from the start.
    pub peak_state: f64,
    /// $\max_t \lVert\tau(t)\rVert_\infty$ of the linearized torque along it.
    pub peak_torque: f64,
    /// $\lVert z(0)\rVert_\infty$ and $\max_t |z_1(t) |$ of the exact chain (25)
    /// from $z(0)$ (`None` when the controller has no coordinates).
    pub z0_max: Option<f64>,
    pub peak_h: Option<f64>,
    /// The horizon of the prediction, s.
    pub horizon: f64,
}

/// Step of the five-point central difference for the closed loop's Jacobian,
/// relative to $\max(1, |x_{e,j}|)$. Truncation goes as $h^4 |f^{(5)}|$, and the
/// torque of a relative-degree-$4n$ law has large high derivatives in $x$ (the
/// spring modes' $\omega^{k}$): at $h = 10^{-3}$ the 4-link arm's poles came out
/// $8.7\cdot10^{-3}$ off, at $10^{-4}$ $8.6\cdot10^{-7}$, at $10^{-5}$ $2\cdot10^{-8}$ but
/// the 3-link triangular chain's rounding ($\sim\epsilon\,C|f|/h$, cancellation in
/// the torque) grew to $1.5\cdot10^{-3}$. $10^{-4}$ keeps every shipped scenario
/// below $10^{-4}$ (`nrfl check`); repeated poles are compared by their centroid
/// ([`nrfl_core::design::spectrum_distance`]).
const FD_STEP: f64 = 1e-4;

/// The closed loop linearized at rest by five-point central differences (the real `f64`
/// plant and controller, not the design's formulas), its eigenvalues, and a
/// linear run from `x0` (RK4, 200 steps per fastest time constant, over
/// $10/\sigma$ of the slowest pole, at most 60 s), plus the exact chain
/// $\dot z = [z_2, \dots, z_r, -Lz]$ from $z(0) = \Phi(x_0)$.
pub fn predict(plant: &dyn nrfl_core::Plant, c: &dyn nrfl_core::Controller, design: &Design, x0: &[f64]) -> Result<Prediction, Error> {
    let n = plant.n_states();
    let m = plant.n_inputs();
    let xe = c.equilibrium().unwrap_or_else(|| vec![0.0; n]);
    let mode = nrfl_core::Mode::default();
    let torque = |x: &[f64], u: &mut [f64]| c.control(0.0, x, &mode, u);
    let field = |x: &[f64], out: &mut [f64]| {
        let mut u = vec![0.0; m];
        torque(x, &mut u);
        nrfl_core::Dynamics::<f64>::xdot(plant, 0.0, x, &u, out);
    };
    let a = five_point_jacobian(field, &xe, n);
    let kt = five_point_jacobian(torque, &xe, m);
    let achieved =
        nrfl_core::design::eigenvalues(&a, n).map_err(|e| Error::NotApplicable(format!("the closed loop linearized at rest: {e}")))?;
    let mismatch = nrfl_core::design::spectrum_distance(&design.poles, &achieved);
    let mut ue = vec![0.0; m];
    torque(&xe, &mut ue);
    let fastest = design.poles.iter().map(|p| p.0.hypot(p.1)).fold(1e-3, f64::max);
    let slowest = design.poles.iter().map(|p| -p.0).fold(f64::INFINITY, f64::min).max(1e-3);
    let horizon = (10.0 / slowest).min(60.0);
    let dt = 1.0 / (200.0 * fastest);
    let steps = ((horizon / dt).ceil() as usize).min(2_000_000);
    let dt = horizon / steps as f64;
    // x' = A dx and tau = ue + K dx
    let mut dx: Vec<f64> = x0.iter().zip(&xe).map(|(a, b)| a - b).collect();
    let lin = |v: &[f64], out: &mut [f64]| {
        for i in 0..n {
            out[i] = (0..n).map(|j| a[i * n + j] * v[j]).sum();
        }
    };
    let tau_peak = |v: &[f64]| (0..m).map(|i| (ue[i] + (0..n).map(|j| kt[i * n + j] * v[j]).sum::<f64>()).abs()).fold(0.0, f64::max);
    let norm = |v: &[f64]| v.iter().zip(&xe).map(|(d, e)| (d + e).abs()).fold(0.0, f64::max);
    let (mut peak_state, mut peak_torque) = (norm(&dx), tau_peak(&dx));
    for _ in 0..steps {
        rk4(&lin, &mut dx, dt);
        peak_state = peak_state.max(norm(&dx));
        peak_torque = peak_torque.max(tau_peak(&dx));
        if !peak_state.is_finite() {
            break;
        }
    }
    let (z0_max, peak_h) = match c.coordinates() {
        Some(k) if k.names().len() == design.gains.len() => {
            let r = design.gains.len();
            let mut z = vec![0.0; r];
            k.transform(x0, &mut z);
            let z0 = z.iter().fold(0.0f64, |s, v| s.max(v.abs()));
            let g = &design.gains;
            let chain = |v: &[f64], out: &mut [f64]| {
                out[..r - 1].copy_from_slice(&v[1..]);
                out[r - 1] = -(0..r).map(|i| g[i] * v[i]).sum::<f64>();
            };
            let mut ph = z[0].abs();
            for _ in 0..steps {
                rk4(&chain, &mut z, dt);
                ph = ph.max(z[0].abs());
            }
            (Some(z0), Some(ph))
        }
        _ => (None, None),
    };
    Ok(Prediction { achieved, mismatch, peak_state, peak_torque, z0_max, peak_h, horizon })
}

/// The Jacobian of `f` ($m$ outputs) at `xe` by five-point central differences,
/// $f'(x) \approx (-f(x+2h) + 8f(x+h) - 8f(x-h) + f(x-2h))/12h$ with
/// $h$ = [`FD_STEP`] $\cdot\max(1, |x_{e,j}|)$; row-major $m \times n$.
fn five_point_jacobian(f: impl Fn(&[f64], &mut [f64]), xe: &[f64], m: usize) -> Vec<f64> {
    let n = xe.len();
    let mut jac = vec![0.0; m * n];
    let mut out = vec![0.0; m];
    for j in 0..n {
        let h = FD_STEP * xe[j].abs().max(1.0);
        let mut x = xe.to_vec();
        for (k, w) in [(2.0, -1.0), (1.0, 8.0), (-1.0, -8.0), (-2.0, 1.0)] {
            x[j] = xe[j] + k * h;
            f(&x, &mut out);
            for i in 0..m {
                jac[i * n + j] += w * out[i] / (12.0 * h);
            }
        }
    }
    jac
}

fn rk4(f: &impl Fn(&[f64], &mut [f64]), x: &mut [f64], dt: f64) {
    let n = x.len();
    let (mut k1, mut k2, mut k3, mut k4) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut y = vec![0.0; n];
    f(x, &mut k1);
    y.iter_mut().zip(x.iter()).zip(&k1).for_each(|((y, x), k)| *y = x + 0.5 * dt * k);
    f(&y, &mut k2);
    y.iter_mut().zip(x.iter()).zip(&k2).for_each(|((y, x), k)| *y = x + 0.5 * dt * k);
    f(&y, &mut k3);
    y.iter_mut().zip(x.iter()).zip(&k3).for_each(|((y, x), k)| *y = x + dt * k);
    f(&y, &mut k4);
    for i in 0..n {
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}
