//! Gains from the chain's scaling and planned paths, shared by both
//! backstepping controllers ([`super::flexjoint2`], [`super::triangular`]).
//!
//! ## Gains: one bandwidth for every step
//!
//! Both controllers write the chain (20) of Sun, Ge, Lee (for the 2-link
//! robot: (31)/(33)) as a first-order strict-feedback chain of $2N$ steps,
//! $\dot\xi_j = F_j + A_j\xi_{j+1}$, with $A_j = 1$ from a position to its velocity and
//! $A_j = a_k$ (the coupling $l$, $e_k$ of (20); $\eta_1, \eta_2$ of (31)) from a velocity to
//! the next level. Scaling step $j$ by $\sigma_j$,
//! $$\sigma_1 = 1,\qquad \sigma_{j+1} = \sigma_j\,\bar A_j/\omega,$$
//! ($\bar A_j$ the coupling at the equilibrium) makes every scaled coupling $\omega$
//! there, and with gains $c_j = \gamma\omega$ the backstepping error dynamics
//! $\dot z_j = -c_j z_j - G_{j-1}z_{j-1} + G_j z_{j+1}$ linearize at the equilibrium to
//! $$\dot z = \omega\,(-\gamma I + S),\qquad S = \text{tridiag}(-1, 0, 1),$$
//! whose eigenvalues are $\omega\big(-\gamma \pm 2i\cos\tfrac{k\pi}{2N+1}\big)$, $k = 1..N$: one
//! bandwidth $\omega$, every mode damped at the same rate $\gamma\omega$ (ratio at least
//! $\gamma/\sqrt{\gamma^2 + 4}$). With unit couplings ($\omega = 1$, the former design) and
//! $c = 4$ or 8 instead, the time scale of the loop was that of the chain's units,
//! not of the plant: the first virtual controls carried the couplings' product
//! (for the 2-link robot $\eta_1\eta_2 = 5\cdot 10^4$) and a spring-loaded start
//! gave $z(0)$ of that size, which the skew terms rotate into $z_1 = q_{1,1}$.
//!
//! **The bandwidth rule.** $\omega = |\prod_j \bar A_j|^{1/(2N)}$: the $2N$-th root of
//! the chain's gain from $v$ to $\xi_1^{(2N)}$ at the equilibrium, the one $\omega$ for
//! which the input's scale $\sigma_{2N}$ (in $\dot{\tilde\xi}_{2N} = \sigma_{2N} v$) equals
//! $\omega$ as well, so all $2N$ steps of the scaled chain, input included, share
//! one time scale and $z$ weighs the $k$-th derivative of the flat output $\xi_1$ by
//! $\omega^{-k}$. For the flexible-joint robots the couplings are stiffnesses over
//! inertias (2-link robot, Table 1: $1, 1, 1, \eta_1 = 100, 1, \eta_2 = 500, 1$, so
//! $\omega = (5\cdot 10^4)^{1/8} = 3.87$, $c_j = 7.7$). $\gamma$ defaults to
//! [`DEFAULT_GAMMA`]. Measured on the 2-link robot from 200 Sobol starts of the box
//! $q_{1,1}, q_{2,1} \in [-3, 3]$, $q_{1,2}, q_{2,2} \in [-1.4, 1.4]$, $\dot q_1 \in [-2, 2]^2$ (domain
//! $10^3$): 188 converge (uniform $c = 4$ with unit couplings: 48), and the rule sits
//! at the optimum of a scan ($\omega = 2.5$: 110, 3: 161, 3.5: 190, 3.87: 188, 4.69:
//! 145, 7: 41, 10: 5; $\gamma = 1$: 110, $\gamma = 3$: 71 at $\omega = 4.69$).
//!
//! What gains cannot do: the triangulating feedback (29) (generically (17)) fixes
//! the rotor accelerations at the start, $u_2 \approx k_1(q_{2,1} - q_{1,1})/m_{1,2}$, before
//! $v$ acts, and the flat output's derivatives carry the springs' loads times the
//! couplings ($\xi_1^{(6)}(0) \approx \eta_1\eta_2(q_{2,1} - q_{1,1})$, $\sim 3\cdot10^5$ for a 6 rad
//! deflection). Every trajectory of the closed loop (29)-(30) is parametrized by
//! $\xi_1$, so unwinding such a start takes $|v| \sim |\xi_1^{(8)}|/(\eta_1\eta_2)$ of the same
//! size: the converged box starts peak at a median $1.2\cdot10^4$ N m (max $1.2\cdot 10^5$)
//! for any $\omega$ of the scan.
//!
//! **Where the rule fails: tune by simulation.** On the vertical 3-link arm of
//! `scenarios/flexjoint3-triangular.toml` (12 steps) the rule gives $\omega = 4.57$, and
//! from starts at rest at the static balance with the link angles in $\pm1.5$ rad 3 of
//! 64 converge (links within $\pm0.05$ rad: all 64, but at a median peak of
//! $1.5\cdot10^4$ N m). The closed loop linearized at the equilibrium ranks a grid of
//! $(\omega, \gamma)$ the other way round (its predicted peak torque from a 0.2 rad start
//! is lowest near the rule), so the choice cannot come from the linearization: the
//! nonlinear terms of the virtual controls of a 12-step chain dominate from a few
//! hundredths of a radian on. `nrfl tune` measures instead (a grid over scenario
//! keys, the scenario's sweep at each point, ranked by starts within a torque budget):
//! $\omega = 1.25$, $\gamma = 3.5$ brings all 32 of those starts to rest and 15 within
//! 500 N m (`scenarios/flexjoint3-basin.toml`). On the 2-link box above no grid point
//! brings more than 12 of 64 starts to rest within 1,000 N m.
//!
//! **No one pair fits the 3-link arms' shipped starts** (peak $|\tau|$ in N m, `nrfl simulate`,
//! 2026-12-22). The horizontal arm of `scenarios/flexjoint3-linearizing.toml` from its
//! start (springs unloaded, at rest) under this controller: at $\gamma = 2$, $\omega$ = 1.5:
//! 83, 2: 10.4, 2.5: 10.2, 3: 326, 3.5: $1.8\cdot10^5$, the rule's 4.57: leaves the domain
//! at 0.44 s ($4.3\cdot10^7$); at $\gamma = 3.5$, $\omega$ = 1: 17.7, 1.25: 8.6, 1.5: 3.5, 2: 47,
//! 2.5: $4\cdot10^5$, 3: leaves. The vertical arm of `scenarios/flexjoint3-triangular.toml`
//! from its start ($q_{1,1} = 0.01$, springs not yet holding gravity) the other way round:
//! at $\gamma = 2$, $\omega \le 2$ leave the domain, 2.5: $10^7$, 3: $7.8\cdot10^4$, 3.87: 424,
//! 4.57: 200; at $\gamma = 3.5$, $\omega$ = 1.25: leaves, 2: 2,763, 3: 176, 4.57: $1.6\cdot10^6$.
//! No point of that grid stays below 500 N m from both starts, so no rule in
//! $\omega$ and $\gamma$ alone can meet the issue's "converges by default from the shipped
//! starts" with bounded torque; the rule stays, and the per-plant answer is `nrfl tune`.
//!
//! ## Planned path: regulation without a step
//!
//! Regulating $\xi_1$ to its rest value $\xi_{1,e}$ from a step puts the whole start
//! into $z(0)$. Instead the controllers can track a reference $r(t)$ for the
//! chain's first coordinate, a flat output of (20): $z_1 = \xi_1 - r$, $\alpha_0 = r$ in
//! the recursion, so the $\dot\alpha_{j-1}$ carry $r$'s derivatives and $v = \alpha_{2N}$
//! uses $r^{(2N)}$. $r$ is the polynomial of degree $2\cdot(2N - 1) + 1 = 4N - 1$ that matches
//! the $2N$ derivatives $\xi_1^{(k)}(t_0)$, $k = 0..2N-1$, of the start (which are
//! functions of the start state: the series of the chain's flow) and reaches
//! $\xi_{1,e}$ with zero derivatives at $t_0 + T$; with $s = (t - t_0)/T$ and
//! $n = 2N$ conditions at each end (two-point Hermite interpolation),
//! $$r = \xi_{1,e} + (1 - s)^n Q(s),\qquad Q(s) = \sum_{m<n} q_m s^m,\quad
//! q_m = \sum_{k \le m}\frac{T^k\,\xi_1^{(k)}(t_0) - T^0[k = 0]\xi_{1,e}}{k!}\binom{n-1+m-k}{m-k}$$
//! ($Q$ is the start's Taylor polynomial times the series of $(1-s)^{-n}$, truncated).
//! Then $z(t_0) = 0$: with the exact model the closed loop follows the path and
//! $V$ stays 0; the gains only correct model and integration errors. After
//! $t_0 + T$ the reference is the rest value (step regulation with $z$ already ~0).
//! The $q_m$, $t_0$ and $T$ are latched in the run's [`Mode`] at the start.
//!
//! **The horizon rule.** Along the path the chain input is (linearized at the
//! equilibrium) $v \approx r^{(2N)}/\prod_j \bar A_j$. [`horizon_for_budget`] picks the
//! shortest $T$ (bisection on $\ln T \in [\ln T_{\min}, \ln T_{\max}]$) whose predicted peak of
//! $|v|$ times the plant's input gain $\partial\tau/\partial v$ at the equilibrium stays
//! within the torque budget (64 grid points of $[0, T]$).
//!
//! **Measured, the path is not the better default**, so it is opt-in
//! (`regulation = "path"`): following the start's own derivatives means following
//! the triangulated chain's free motion, which from a loaded spring diverges within
//! ~0.1 s (rotor 2 at $\sim 3000$ rad/s$^2$), while the short horizons that turn it
//! round need $r^{(2N)} \sim \xi_1(0)\,T^{-2N}$. On the 2-link box above it converges
//! 37 of 200 (step with the same gains: 188); from the section 4 start it peaks at
//! 273 N m (step: 138 N m); and the linear prediction of the feedforward misses
//! the drift terms (budget 200 N m, measured 273 N m; on the 3-link arm $10^7$).
//! It does what it promises for the error: $z(t_0) = 0$ and $V$ stays at the
//! integration error along the run (tests).

use nrfl_core::design::{GainDesign, eigenvalues};
use nrfl_core::{Error, Jet, Mode};

/// The default damping ratio $\gamma$ of every step ($c_j = \gamma\omega$): 2 damps each
/// linearized mode $\omega(-\gamma \pm 2i\cos\frac{k\pi}{2N+1})$ with ratio at least $1/\sqrt2$.
pub const DEFAULT_GAMMA: f64 = 2.0;

/// Mode id of a run that tracks a planned path (memory: $t_0$, $T$, $q_0..q_{n-1}$).
pub const MODE_PATH: u32 = 1;

/// The bandwidth rule: $\omega = |\prod_j \bar A_j|^{1/(2N)}$ for the $2N - 1$ first-order
/// couplings `couplings` (all nonzero) at the equilibrium: the $2N$-th root of the
/// chain's gain from $v$ to $\xi_1^{(2N)}$, so the input's scaled coupling $\sigma_{2N}$ is $\omega$ too.
pub fn bandwidth(couplings: &[f64]) -> f64 {
    let s: f64 = couplings.iter().map(|a| a.abs().ln()).sum();
    (s / (couplings.len() + 1) as f64).exp()
}

/// The step scales $\sigma_1..\sigma_{2N}$ for first-order couplings `couplings` and bandwidth $\omega$.
pub fn step_scales(couplings: &[f64], omega: f64) -> Vec<f64> {
    let mut s = vec![1.0];
    for a in couplings {
        let last = *s.last().unwrap_or(&1.0);
        s.push(last * a / omega);
    }
    s
}

/// $\binom{a}{b}$ as f64.
fn binom(a: usize, b: usize) -> f64 {
    (0..b).fold(1.0, |acc, i| acc * (a - i) as f64 / (i + 1) as f64)
}

/// The path's $Q$ coefficients from the start's Taylor coefficients `taylor`
/// ($\xi_1^{(k)}(t_0)/k!$, $k < n$), the rest value and the horizon.
pub fn path_coefficients(taylor: &[f64], rest: f64, horizon: f64) -> Vec<f64> {
    let n = taylor.len();
    let d: Vec<f64> = taylor.iter().enumerate().map(|(k, c)| if k == 0 { c - rest } else { c * horizon.powi(k as i32) }).collect();
    (0..n).map(|m| (0..=m).map(|k| d[k] * binom(n - 1 + m - k, m - k)).sum()).collect()
}

/// $r(t + h)$ as a series in $h$ with `len` coefficients, for the path `q`
/// (rest value `rest`, start `t0`, horizon `horizon`); constant after the horizon.
pub fn reference_jet(q: &[f64], rest: f64, t0: f64, horizon: f64, t: f64, len: usize) -> Jet {
    let s = (t - t0) / horizon;
    if !(s < 1.0) {
        return Jet::constant(rest);
    }
    let n = q.len();
    let mut sj = Jet::variable(s.max(0.0), len);
    sj.set_coeff(1, 1.0 / horizon);
    let one_minus = -sj + 1.0;
    let mut qj = Jet::constant(q[n - 1]);
    for &c in q[..n - 1].iter().rev() {
        qj = qj * sj + c;
    }
    let mut p = Jet::constant(1.0);
    for _ in 0..n {
        p *= one_minus;
    }
    p * qj + rest
}

/// The $k$-th derivative of the path at $s = (t - t_0)/T$ (for the horizon rule), by
/// the same series.
fn path_derivative(q: &[f64], horizon: f64, s: f64, k: usize) -> f64 {
    reference_jet(q, 0.0, 0.0, horizon, s * horizon, k + 1).derivative(k)
}

/// The predicted peak of $|r^{(2N)}|$ over the path for the start's Taylor
/// coefficients `taylor` and horizon $T$ (64 grid points of $[0, T)$).
pub fn predicted_peak_top_derivative(taylor: &[f64], rest: f64, horizon: f64) -> f64 {
    let q = path_coefficients(taylor, rest, horizon);
    let n = taylor.len();
    (0..64).map(|i| path_derivative(&q, horizon, i as f64 / 64.0, n).abs()).fold(0.0, f64::max)
}

/// Smallest horizon tried by [`horizon_for_budget`] (s).
pub const MIN_HORIZON: f64 = 0.05;
/// Largest horizon tried by [`horizon_for_budget`] (s).
pub const MAX_HORIZON: f64 = 20.0;

/// The horizon rule: the shortest $T \in [$[`MIN_HORIZON`], [`MAX_HORIZON`]$]$ with
/// `gain` $\cdot\max|r^{(2N)}| \le$ `budget` (bisection on $\ln T$, the prediction
/// falls with $T$ wherever the start's high derivatives do not dominate); the
/// longest if none fits.
pub fn horizon_for_budget(taylor: &[f64], rest: f64, gain: f64, budget: f64) -> f64 {
    let fits = |t: f64| gain * predicted_peak_top_derivative(taylor, rest, t) <= budget;
    if fits(MIN_HORIZON) {
        return MIN_HORIZON;
    }
    if !fits(MAX_HORIZON) {
        return MAX_HORIZON;
    }
    let (mut lo, mut hi) = (MIN_HORIZON.ln(), MAX_HORIZON.ln());
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if fits(mid.exp()) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi.exp()
}

/// Points of the log-spaced scan of [`shortest_horizon_scan`] (ratio 1.064 between neighbours).
const HORIZON_SCAN: usize = 97;

/// The shortest $T \in [$[`MIN_HORIZON`], [`MAX_HORIZON`]$]$ whose predicted peak
/// `peak(T)` is within `budget`, for predictions that are not monotone in $T$
/// (short horizons need large top derivatives, long ones follow the start's
/// Taylor polynomial, whose terms grow as $T^k$): a log-spaced scan finds the
/// first fitting point, bisection on $\ln T$ the boundary below it; if no point
/// fits, the scan's minimizer.
pub fn shortest_horizon_scan(peak: impl Fn(f64) -> f64, budget: f64) -> f64 {
    let (lo, hi) = (MIN_HORIZON.ln(), MAX_HORIZON.ln());
    let at = |i: usize| match i {
        0 => MIN_HORIZON,
        i if i + 1 == HORIZON_SCAN => MAX_HORIZON,
        i => (lo + (hi - lo) * i as f64 / (HORIZON_SCAN - 1) as f64).exp(),
    };
    let mut best = (f64::INFINITY, MAX_HORIZON);
    for i in 0..HORIZON_SCAN {
        let t = at(i);
        let p = peak(t);
        if p <= budget {
            if i == 0 {
                return t;
            }
            let (mut a, mut b) = (at(i - 1).ln(), t.ln());
            for _ in 0..30 {
                let mid = 0.5 * (a + b);
                if peak(mid.exp()) <= budget {
                    b = mid;
                } else {
                    a = mid;
                }
            }
            return b.exp();
        }
        if p < best.0 {
            best = (p, t);
        }
    }
    best.1
}

/// The mode that latches a path: $t_0$, $T$, then the coefficients.
pub fn path_mode(t0: f64, horizon: f64, q: &[f64]) -> Mode {
    let mut v = vec![t0, horizon];
    v.extend_from_slice(q);
    Mode::with_memory(MODE_PATH, &v)
}

/// The latched path of `mode` with `n` coefficients: $(t_0, T, q)$, if the mode tracks one.
pub fn latched_path(mode: &Mode, n: usize) -> Option<(f64, f64, &[f64])> {
    (mode.id == MODE_PATH).then(|| (mode.memory[0], mode.memory[1], &mode.memory[2..2 + n]))
}

/// The [`nrfl_core::Switching`] of a controller whose only mode is a planned
/// path latched at the start by its `start_mode(t0, x)`: no guards, no
/// switches, modes named `path` and `step`. `path_switching!(for Type)` or, for a
/// generic type, `path_switching!(<P: Bound> for Type<P>)`.
macro_rules! path_switching {
    ($(<$($g:ident: $b:path),*>)? for $t:ty) => {
        /// A planned path is latched in the start mode; there are no switches.
        impl$(<$($g: $b),*>)? nrfl_core::Switching for $t {
            fn initial_mode(&self, t: f64, x: &[f64]) -> nrfl_core::Mode {
                self.start_mode(t, x)
            }
            fn n_guards(&self, _mode: &nrfl_core::Mode) -> usize {
                0
            }
            fn guards(&self, _t: f64, _x: &[f64], _mode: &nrfl_core::Mode, _out: &mut [f64]) {}
            fn on_guard(&self, _t: f64, _x: &[f64], mode: &nrfl_core::Mode, _index: usize) -> nrfl_core::Mode {
                *mode
            }
            fn mode_name(&self, mode: &nrfl_core::Mode) -> String {
                if mode.id == $crate::backstepping::design::MODE_PATH { "path".into() } else { "step".into() }
            }
        }
    };
}
pub(crate) use path_switching;

/// A planned path's horizon: fixed, or from a torque budget ([`horizon_for_budget`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Horizon {
    Fixed(f64),
    Budget(f64),
    /// The horizon of least predicted peak ([`shortest_horizon_scan`] with budget 0).
    LeastPeak,
}

impl Horizon {
    /// Checks that the horizon (seconds) or the budget (N m) is positive and finite.
    pub fn check(self) -> Result<Self, Error> {
        match self {
            Horizon::Fixed(t) if !(t.is_finite() && t > 0.0) => {
                Err(Error::invalid("controller.horizon", t, "the path's horizon must be positive and finite (seconds)"))
            }
            Horizon::Budget(b) if !(b.is_finite() && b > 0.0) => {
                Err(Error::invalid("controller.torque_budget", b, "the torque budget must be positive and finite"))
            }
            _ => Ok(self),
        }
    }
}

/// The default torque budget of the horizon rule (N m for the robots).
pub const DEFAULT_TORQUE_BUDGET: f64 = 200.0;

/// Checks a bandwidth $\omega$ and a damping factor $\gamma$ (both positive and finite).
pub fn check_bandwidth(omega: f64, gamma: f64) -> Result<(), Error> {
    if !(omega.is_finite() && omega > 0.0) {
        return Err(Error::invalid("controller.omega", omega, "the bandwidth must be positive and finite"));
    }
    if !(gamma.is_finite() && gamma > 0.0) {
        return Err(Error::invalid("controller.gamma", gamma, "the damping factor must be positive and finite"));
    }
    Ok(())
}

/// The scenario keys both backstepping specs share: `omega`/`gamma` (the bandwidth
/// design) exclude given gains, and `horizon`/`torque_budget` need `regulation = "path"`.
/// Returns the planned path's horizon, if the run tracks one.
pub fn check_design_keys(
    gains_given: bool,
    omega: Option<f64>,
    gamma: Option<f64>,
    regulation: Option<Regulation>,
    horizon: Option<f64>,
    torque_budget: Option<f64>,
) -> Result<Option<Horizon>, Error> {
    if gains_given && (omega.is_some() || gamma.is_some()) {
        return Err(Error::invalid(
            "controller.omega",
            omega.or(gamma).unwrap_or_default(),
            "`omega`/`gamma` set the bandwidth design: give them instead of `c`/`gains`, not with them",
        ));
    }
    match (regulation.unwrap_or_default(), horizon, torque_budget) {
        (Regulation::Path, Some(t), None) => Horizon::Fixed(t).check().map(Some),
        (Regulation::Path, None, b) => Horizon::Budget(b.unwrap_or(DEFAULT_TORQUE_BUDGET)).check().map(Some),
        (Regulation::Path, Some(t), Some(_)) => {
            Err(Error::invalid("controller.horizon", t, "give either `horizon` or `torque_budget`, not both"))
        }
        (Regulation::Step, None, None) => Ok(None),
        (Regulation::Step, h, b) => Err(Error::invalid(
            "controller.horizon",
            h.or(b).unwrap_or_default(),
            "`horizon`/`torque_budget` plan a path: they need `regulation = \"path\"`",
        )),
    }
}

/// The poles the design predicts: the eigenvalues of the error dynamics
/// $\dot z_j = -c_j z_j - G_{j-1}z_{j-1} + G_j z_{j+1}$ linearized at the equilibrium,
/// $\dot z = (-\mathrm{diag}(c) + \mathrm{skew}(G))\,z$, for gains `gains` ($2N$) and the
/// scaled couplings `couplings` $G_1..G_{2N-1}$ there ($\omega$ each under the bandwidth
/// design: poles $\omega(-\gamma \pm 2i\cos\frac{k\pi}{2N+1})$).
pub fn error_poles(gains: &[f64], couplings: &[f64]) -> Result<Vec<(f64, f64)>, String> {
    let n = gains.len();
    if couplings.len() + 1 != n {
        return Err(format!("error_poles: {n} gains need {} couplings, got {}", n.saturating_sub(1), couplings.len()));
    }
    let mut a = vec![0.0; n * n];
    for j in 0..n {
        a[j * n + j] = -gains[j];
        if j + 1 < n {
            a[j * n + j + 1] = couplings[j];
            a[(j + 1) * n + j] = -couplings[j];
        }
    }
    eigenvalues(&a, n)
}

/// The [`GainDesign`] report of a backstepping controller with bandwidth `omega`
/// (`None`: gains given, unit or unscaled couplings), its gains and scaled couplings.
pub fn gain_design(omega: Option<f64>, gains: &[f64], couplings: &[f64]) -> Option<GainDesign> {
    let rule = match omega {
        Some(w) => format!(
            "bandwidth omega = {w:.4} (|prod of the chain's couplings|^(1/{})), gains gamma*omega with gamma = {:.4}",
            gains.len(),
            gains[0] / w
        ),
        None => format!("given gains c = {gains:?}"),
    };
    Some(GainDesign { rule, gains: gains.to_vec(), poles: error_poles(gains, couplings).ok()? })
}

/// How the controllers regulate: `"step"` (the original) or `"path"` (a planned path).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Regulation {
    #[default]
    Step,
    Path,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The path matches the start's derivatives at $s = 0$ and rests with zero
    /// derivatives at $s = 1$ (two-point Hermite conditions), for $n = 8$.
    #[test]
    fn path_meets_both_ends() {
        let taylor = [0.7, -1.3, 2.0, 5.0, -40.0, 300.0, 1e3, -2e4];
        let (rest, t_h) = (0.25, 1.7);
        let q = path_coefficients(&taylor, rest, t_h);
        let j0 = reference_jet(&q, rest, 0.0, t_h, 0.0, 8);
        for k in 0..8 {
            // values of size up to 2e4 through coefficients q_m ~ binom(15, 7) 2e4 T^7: 1e-9 relative
            assert!((j0.coeff(k) - taylor[k]).abs() <= 1e-9 * taylor[k].abs().max(1.0), "order {k}: {} vs {}", j0.coeff(k), taylor[k]);
        }
        let j1 = reference_jet(&q, rest, 0.0, t_h, t_h * (1.0 - 1e-9), 8);
        assert!((j1.coeff(0) - rest).abs() < 1e-9);
        for k in 1..8 {
            // (1 - s)^8 Q at 1 - 1e-9: the k-th derivative is O((1e-9)^(8-k)) * Q scale
            assert!(j1.coeff(k).abs() < 1e-3, "order {k}: {}", j1.coeff(k));
        }
        assert_eq!(reference_jet(&q, rest, 0.0, t_h, t_h, 8).coeff(0), rest);
    }

    /// Longer horizons need smaller top derivatives for a start at rest, and the
    /// rule returns a horizon that fits.
    #[test]
    fn horizon_rule_fits_the_budget() {
        let taylor = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let a = predicted_peak_top_derivative(&taylor, 0.0, 1.0);
        let b = predicted_peak_top_derivative(&taylor, 0.0, 2.0);
        // r^(8) scales exactly as T^-8 for a start at rest
        assert!((a / b - 256.0).abs() < 1e-6 * 256.0, "{a} {b}");
        let t = horizon_for_budget(&taylor, 0.0, 0.01, 50.0);
        assert!(0.01 * predicted_peak_top_derivative(&taylor, 0.0, t) <= 50.0);
        assert!(0.01 * predicted_peak_top_derivative(&taylor, 0.0, t * 0.99) > 50.0);
    }

    /// The scan finds the first fitting horizon of a U-shaped prediction (which the
    /// bisection of [`horizon_for_budget`] misses: both ends fail) and else its minimizer.
    #[test]
    fn horizon_scan_handles_u_shaped_predictions() {
        let peak = |t: f64| (t - 3.0) * (t - 3.0) + 1.0;
        let t = shortest_horizon_scan(peak, 2.0);
        // the boundary t = 2 by 30 bisections of a grid cell of ratio 1.064
        assert!((t - 2.0).abs() < 1e-6, "{t}");
        let m = shortest_horizon_scan(peak, 0.5);
        // no point fits: the grid point nearest the minimum, within a cell (6.4 %) of t = 3
        assert!((m - 3.0).abs() < 0.065 * 3.0, "{m}");
        assert_eq!(shortest_horizon_scan(|_| 0.0, 1.0), MIN_HORIZON);
    }

    /// The bandwidth design's error dynamics $\omega(-\gamma I + S)$ have the closed-form
    /// eigenvalues $\omega(-\gamma \pm 2i\cos\frac{k\pi}{2N+1})$ (the tridiagonal
    /// Toeplitz spectrum): faer's eigenvalues of the assembled matrix agree.
    #[test]
    fn error_poles_match_the_closed_form() {
        for big_n in [2usize, 4, 6] {
            let (w, g) = (3.87, 2.0);
            let p = error_poles(&vec![g * w; 2 * big_n], &vec![w; 2 * big_n - 1]).unwrap();
            let mut expected: Vec<(f64, f64)> = (1..=big_n)
                .flat_map(|k| {
                    let im = 2.0 * w * (k as f64 * std::f64::consts::PI / (2 * big_n + 1) as f64).cos();
                    [(-g * w, im), (-g * w, -im)]
                })
                .collect();
            nrfl_core::design::sort_poles(&mut expected);
            // a normal matrix (diagonal plus skew): eigenvalues well conditioned, 1e-12 relative
            for (a, b) in p.iter().zip(&expected) {
                assert!((a.0 - b.0).abs() < 1e-12 * w && (a.1 - b.1).abs() < 1e-12 * w, "N = {big_n}: {a:?} vs {b:?}");
            }
        }
        assert!(error_poles(&[1.0, 2.0], &[]).is_err());
    }

    #[test]
    fn design_keys_are_checked_together() {
        assert_eq!(check_design_keys(false, None, None, None, None, None).unwrap(), None);
        assert_eq!(
            check_design_keys(false, None, None, Some(Regulation::Path), None, None).unwrap(),
            Some(Horizon::Budget(DEFAULT_TORQUE_BUDGET))
        );
        assert_eq!(check_design_keys(true, None, None, Some(Regulation::Path), Some(2.0), None).unwrap(), Some(Horizon::Fixed(2.0)));
        for bad in [
            check_design_keys(true, Some(3.0), None, None, None, None),
            check_design_keys(false, None, None, None, Some(1.0), None),
            check_design_keys(false, None, None, Some(Regulation::Path), Some(1.0), Some(5.0)),
            check_design_keys(false, None, None, Some(Regulation::Path), Some(-1.0), None),
            check_design_keys(false, None, None, Some(Regulation::Path), None, Some(f64::NAN)),
        ] {
            let e = bad.unwrap_err().to_string();
            assert!(e.contains("controller."), "{e}");
        }
    }

    #[test]
    fn bandwidth_is_the_geometric_mean() {
        let w = bandwidth(&[1.0, 1.0, 1.0, 100.0, 1.0, 500.0, 1.0]);
        assert!((w - 5e4f64.powf(1.0 / 8.0)).abs() < 1e-12);
        // then the last scale sigma_8 = prod A / w^7 is w as well
        let s8 = *step_scales(&[1.0, 1.0, 1.0, 100.0, 1.0, 500.0, 1.0], w).last().unwrap();
        assert!((s8 - w).abs() < 1e-12 * w);
        let s = step_scales(&[1.0, 100.0, 1.0], 10.0);
        assert_eq!(s, vec![1.0, 0.1, 1.0, 0.1]);
    }
}
