//! The backstepping paper, Theorem 1, generic: the nonregular triangulating feedback
//! (10), (17)-(19) for the class (6)-(7) under Assumption 1 with $m \ge n$,
//! the chain (20) it produces, and integrator backstepping on that chain.
//!
//! ## The class
//!
//! $$\ddot x = f(\bar x) + H(\bar x)\,y + G(\bar x)\,u \quad (6),\qquad \ddot y = u \quad (7),
//! \qquad \bar x = (x, \dot x),\ x \in \mathbb R^n,\ y, u \in \mathbb R^m,\ m \ge n,$$
//! with (Assumption 1) $H = P H_0$, $G = P G_0$, $P > 0$, $H_0$ upper triangular
//! with $h_{i,i} \ne 0$ (8) and $G_0$ strictly upper triangular with
//! $g_{i,i+1} \ne 0$ (9). A plant gives $f$, $P^{-1}$, $H_0$, $G_0$ through
//! [`Assumption1Of`] (the flexible-joint robots: $P^{-1} = M_1$, $H_0 = K_e$,
//! $G_0 = -M_2$); [`check_assumption_1`] verifies the structure at sample states.
//! With $d_i$ the rows of $P^{-1}$, (6) reads (11):
//! $d_i(\ddot x - f) = \sum_{j \ge i} h_{i,j} y_j + \sum_{j \ge i+1} g_{i,j} u_j$.
//!
//! ## The feedback ([`triangulate`])
//!
//! 1. $m > n$: (10), with the index of the printed second-to-last line corrected
//!    (it is $u_{m-1} = \alpha_{m-1}$, not $\alpha_{n+2}$):
//!    $u_j = \alpha_j = y_{j+1} + \psi_j(y_{n+1}, \dots, y_j)$, $j = n+1..m-1$,
//!    $u_m = \alpha_m = x_1 + \psi_m(y_{n+1}, \dots, y_m)$.
//! 2. The prescribed $x$-accelerations (14), $\sigma_i = x_{i+1} + \varphi_i(\varsigma, x_1..x_i)$,
//!    $i < n$, $\varsigma = (y_{n+1}, \dot y_{n+1}, \dots, y_m, \dot y_m)$, and, from row $n$ of (11)
//!    (13)/(15): $\ddot x_n = l\,y_n + \kappa$,
//!    $$l = \frac{h_{n,n}}{d_{n,n}},\qquad
//!    \kappa = f_n + d_{n,n}^{-1}\Big[\sum_{j=n+1}^m (h_{n,j}y_j + g_{n,j}\alpha_j) - \sum_{j=1}^{n-1} d_{n,j}(\sigma_j - f_j)\Big].$$
//! 3. Rows $n-1, \dots, 1$ of (11) solved backwards for $u_n, \dots, u_2$ (17):
//!    $u_{i+1} = c_{i+1} + e_{i+1}y_i$,
//!    $$c_{i+1} = g_{i,i+1}^{-1}\Big[d_i(\sigma - f) - \sum_{j=i+1}^m h_{i,j}y_j - \sum_{j=i+2}^m g_{i,j}u_j\Big],\qquad
//!    e_{i+1} = -\frac{h_{i,i}}{g_{i,i+1}}$$
//!    (the printed (16) ends its second sum at $n$; it is $m$: with $m > n$ the
//!    inputs $\alpha_{n+1..m}$ enter every row).
//! 4. $u_1 = v$ (18).
//!
//! The closed loop is the chain (20), levels (top to bottom)
//! $y_{n+1}, \dots, y_m, x_1, \dots, x_n, y_n, \dots, y_1$ ([`chain_order`]):
//! each level's acceleration is $a_k\,(\text{next level}) + b_k$ with
//! $a = 1, b = \psi$ on the $y_{n+1..m}$ levels, $a = 1, b = \varphi$ on $x_{1..n-1}$,
//! $a = l, b = \kappa$ on $x_n$, $a = e_k, b = c_k$ on $y_k$ ($k = n..2$), and $\ddot y_1 = v$.
//! $a_k$, $b_k$ depend only on the levels above and the own velocity, so (20)
//! is in strict-feedback form in $\xi = (\text{pos}_1, \text{vel}_1, \dots, \text{pos}_N, \text{vel}_N)$, $N = n + m$.
//!
//! ## Backstepping (our design: the paper prints no gains)
//!
//! The scenario default is the bandwidth design of [`super::design`] (every
//! scaled coupling $\omega$, gains $\gamma\omega$); below the unit scaling ($\omega = 1$) that
//! `c`/`gains` select. As in [`super::flexjoint2`], the chain is scaled first: level $k$ by
//! $s_k$, $s_1 = 1$, $s_{k+1} = s_k\bar a_k$, $\bar a_k$ the coupling at the
//! closed-loop equilibrium, so the scaled couplings $\tilde a_k = a_k/\bar a_k$
//! are 1 where the couplings are constant (the flexible-joint robots) and
//! near 1 around the equilibrium otherwise (unscaled, the skew terms
//! $a_k z_k z_{k+1}$ make the loop ring at $\sim\sqrt{a_k}$, see there). In the
//! first-order form $\dot{\tilde\xi}_j = F_j + G_j\tilde\xi_{j+1}$ ($\tilde\xi_{2N+1} = v$; $F = 0, G = 1$
//! on positions, $F = s_k b_k$, $G = \tilde a_k$ on velocities, $G_{2N} = s_N$):
//! $$z_j = \tilde\xi_j - \alpha_{j-1},\quad
//! \alpha_j = G_j^{-1}\big(-c_j z_j - F_j + \dot\alpha_{j-1} - G_{j-1}z_{j-1}\big),\quad v = \alpha_{2N},$$
//! give $\dot z_j = -c_j z_j - G_{j-1}z_{j-1} + G_j z_{j+1}$, so
//! $$V = \tfrac12\textstyle\sum_j z_j^2,\qquad \dot V = -\sum_j c_j z_j^2 \le -2\min_j c_j\,V.$$
//! The map $\xi \mapsto z$ is triangular with unit diagonal (a global
//! diffeomorphism where the couplings do not vanish), and $z = 0$ is the rest
//! point found top-down from $a_k\,\text{pos}_{k+1} + b_k = 0$.
//! The $\dot\alpha_{j-1}$ (up to order $2N - 1$ of $\alpha_1$) are exact, by
//! Taylor mode: the chain's flow from $\xi$ with $v = 0$ is expanded by Picard
//! iteration on [`Jet`]s (the input reaches $\alpha_j$'s series only beyond
//! the order $2N - j$ that $v$ uses).
//!
//! **Compiled.** For a plant whose form exists on symbols
//! ([`CascadeForm::on_symbols`]: the flexible-joint robots) the step law's
//! $w \mapsto v$ is traced once at build ([`crate::compiled`]) and the
//! controller evaluates that tape (equal to the jet code, tested). Where the
//! plant's input map traces too ([`CascadeForm::plant_input_on_symbols`]: the
//! flexible-joint robots' explicit motor torque), the whole step law
//! $[w, x] \mapsto \tau$, (19) included, is one tape, evaluated on `f64` and on
//! lanes (batched sweeps); elsewhere (19) and the partial feedback stay `f64` code.

use std::fmt::Debug;

use nrfl_core::jet::JET_CAPACITY;
use nrfl_core::mechanics::is_positive_definite;
use nrfl_core::trace::Sym;
use nrfl_core::{
    Assumption1Of, CascadeDims, CascadeForm, Control, Controller, Coordinates, Error, Jet, Mode, Plant, Scalar, Singular, SingularSurface,
    Switching,
};
use serde::{Deserialize, Serialize};

use super::design::{self, Regulation};
pub use super::design::{DEFAULT_TORQUE_BUDGET, Horizon};
use crate::compiled::CompiledLaw;

/// A level of the chain (20): an unactuated $x_i$ or an actuated $y_j$ (0-based indices).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coord {
    X(usize),
    Y(usize),
}

/// The levels of (20) top to bottom: $y_{n+1}, \dots, y_m, x_1, \dots, x_n, y_n, \dots, y_1$.
pub fn chain_order(n: usize, m: usize) -> Vec<Coord> {
    (n..m).map(Coord::Y).chain((0..n).map(Coord::X)).chain((0..n).rev().map(Coord::Y)).collect()
}

/// The design functions $\psi_j$ of (10) and $\varphi_i$ of (14) (Remark 4).
/// Both default to zero ([`ZeroDesign`]). Indices are the paper's (1-based).
pub trait DesignFunctions: Debug + Clone + Send + Sync + 'static {
    /// $\psi_j(y_{n+1}, \dots, y_j)$, $j = n+1..m$; `ys` $= [y_{n+1}, \dots, y_j]$.
    fn psi<S: Scalar>(&self, _j: usize, _ys: &[S]) -> S {
        S::zero()
    }
    /// $\varphi_i(\varsigma, x_1, \dots, x_i)$, $i = 1..n-1$; `varsigma` $= [y_{n+1}, \dot y_{n+1}, \dots, y_m, \dot y_m]$.
    fn phi<S: Scalar>(&self, _i: usize, _varsigma: &[S], _xs: &[S]) -> S {
        S::zero()
    }
}

/// $\psi = 0$, $\varphi = 0$: the chain (20) with pure integrator couplings above $x_n$.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ZeroDesign;

impl DesignFunctions for ZeroDesign {}

/// Everything Theorem 1's construction produces at one state.
#[derive(Debug, Clone, PartialEq)]
pub struct Triangulation<S> {
    /// The feedback (19): $u = \alpha(\bar x, y, \dot y) + \beta v$, $\beta = e_1$.
    pub u: Vec<S>,
    /// The prescribed $\ddot x$: $\sigma_i = x_{i+1} + \varphi_i$ ($i < n$), $\sigma_n = l y_n + \kappa$.
    pub sigma: Vec<S>,
    /// $l = h_{n,n}/d_{n,n}$ of (15).
    pub l: S,
    /// $\kappa$ of (15).
    pub kappa: S,
    /// $e_k$ of (17), `e[k - 2]` for $k = 2..n$.
    pub e: Vec<S>,
    /// $c_k$ of (17), `c[k - 2]` for $k = 2..n$.
    pub c: Vec<S>,
    /// The couplings $a_k$ of (20), level $k$ to level $k + 1$ ([`chain_order`]), $N - 1$ of them.
    pub coupling: Vec<S>,
    /// The offsets $b_k$ of (20), $N$ of them (the last is $v$).
    pub offset: Vec<S>,
}

/// The cascade state $w = [x, \dot x, y, \dot y]$ split into its parts.
fn parts<S>(w: &[S], n: usize, m: usize) -> (&[S], &[S], &[S], &[S]) {
    let (x, r) = w.split_at(n);
    let (xd, r) = r.split_at(n);
    let (y, yd) = r.split_at(m);
    (x, xd, y, &yd[..m])
}

/// Theorem 1's feedback (10), (17)-(19) and the chain (20) at the cascade state
/// $w = [x, \dot x, y, \dot y]$ for chain input $v$. Works on any scalar (the
/// backstepping runs it on [`Jet`]s). Needs $m \ge n \ge 1$ (checked by
/// [`check_assumption_1`]); where $d_{n,n}$ or a $g_{i,i+1}$ vanishes the result is non-finite.
pub fn triangulate<S: Scalar, C: Assumption1Of<S> + ?Sized, D: DesignFunctions>(c: &C, design: &D, w: &[S], v: S) -> Triangulation<S> {
    let (n, m) = (c.n_x(), c.n_y());
    let (x, xd, y, yd) = parts(w, n, m);
    let mut f = vec![S::zero(); n];
    let mut d = vec![S::zero(); n * n];
    let mut h = vec![S::zero(); n * m];
    let mut g = vec![S::zero(); n * m];
    c.drift(x, xd, &mut f);
    c.factor(x, xd, &mut d, &mut h, &mut g);
    let mut u = vec![S::zero(); m];
    // (10): the extra inputs close the y_{n+1..m} chain onto x_1
    for j in n..m {
        let psi = design.psi(j + 1, &y[n..=j]);
        u[j] = if j + 1 < m { y[j + 1] + psi } else { x[0] + psi };
    }
    let varsigma: Vec<S> = (n..m).flat_map(|j| [y[j], yd[j]]).collect();
    // (14)
    let mut sigma = vec![S::zero(); n];
    let mut phi = vec![S::zero(); n];
    for i in 0..n - 1 {
        phi[i] = design.phi(i + 1, &varsigma, &x[..=i]);
        sigma[i] = x[i + 1] + phi[i];
    }
    // (13)/(15): row n of (11)
    let r = n - 1;
    let mut acc = S::zero();
    for j in n..m {
        acc += h[r * m + j] * y[j] + g[r * m + j] * u[j];
    }
    for j in 0..r {
        acc -= d[r * n + j] * (sigma[j] - f[j]);
    }
    let dnn = d[r * n + r];
    let l = h[r * m + r] / dnn;
    let kappa = f[r] + acc / dnn;
    sigma[r] = l * y[r] + kappa;
    // (17): rows n-1..1 of (11) give u_n..u_2
    let mut e = vec![S::zero(); n.saturating_sub(1)];
    let mut cc = vec![S::zero(); n.saturating_sub(1)];
    for i in (0..n - 1).rev() {
        let mut s = S::zero();
        for k in 0..n {
            s += d[i * n + k] * (sigma[k] - f[k]);
        }
        for j in i + 1..m {
            s -= h[i * m + j] * y[j];
        }
        for j in i + 2..m {
            s -= g[i * m + j] * u[j];
        }
        let gi = g[i * m + i + 1];
        cc[i] = s / gi;
        e[i] = -(h[i * m + i] / gi);
        u[i + 1] = cc[i] + e[i] * y[i];
    }
    // (18)
    u[0] = v;
    let order = chain_order(n, m);
    let big_n = order.len();
    let mut coupling = Vec::with_capacity(big_n - 1);
    let mut offset = Vec::with_capacity(big_n);
    for &lev in &order[..big_n - 1] {
        let (a, b) = match lev {
            Coord::Y(j) if j >= n => (S::one(), design.psi(j + 1, &y[n..=j])),
            Coord::X(i) if i + 1 < n => (S::one(), phi[i]),
            Coord::X(_) => (l, kappa),
            Coord::Y(k) => (e[k - 1], cc[k - 1]),
        };
        coupling.push(a);
        offset.push(b);
    }
    offset.push(v);
    Triangulation { u, sigma, l, kappa, e, c: cc, coupling, offset }
}

/// Chain state $\xi$ (positions and velocities of the levels of (20), interleaved)
/// from the cascade state $w = [x, \dot x, y, \dot y]$.
pub fn chain_from_cascade<S: Copy>(w: &[S], n: usize, m: usize) -> Vec<S> {
    let (x, xd, y, yd) = parts(w, n, m);
    chain_order(n, m)
        .iter()
        .flat_map(|c| match *c {
            Coord::X(i) => [x[i], xd[i]],
            Coord::Y(j) => [y[j], yd[j]],
        })
        .collect()
}

/// The inverse of [`chain_from_cascade`].
pub fn cascade_from_chain<S: Copy>(xi: &[S], n: usize, m: usize, w: &mut [S]) {
    for (k, c) in chain_order(n, m).iter().enumerate() {
        let (p, v) = match *c {
            Coord::X(i) => (i, n + i),
            Coord::Y(j) => (2 * n + j, 2 * n + m + j),
        };
        w[p] = xi[2 * k];
        w[v] = xi[2 * k + 1];
    }
}

/// Relative size below which an entry counts as zero in the structure checks:
/// the factors are computed in floating point (e.g. $M_1 \cdot M_1^{-1}K_e$), so exact
/// zeros come out at ~1e-16 relative; 1e-9 is far above that and far below any physical ratio.
const STRUCT_TOL: f64 = 1e-9;

/// Deterministic sample cascade states: the origin and pseudo-random points in $[-1, 1]$.
fn sample_states(dim: usize) -> Vec<Vec<f64>> {
    let mut seed = 0x2545F4914F6CDD1Du64;
    let mut out = vec![vec![0.0; dim]];
    for _ in 0..8 {
        out.push(
            (0..dim)
                .map(|_| {
                    seed ^= seed << 13;
                    seed ^= seed >> 7;
                    seed ^= seed << 17;
                    (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
                })
                .collect(),
        );
    }
    out
}

/// Checks that the cascade is in the class of Theorem 1: $m \ge n \ge 1$, and at
/// sample states $P^{-1}$ symmetric positive definite, $H_0$ upper triangular with
/// $h_{i,i} \ne 0$ (8), $G_0$ strictly upper triangular with $g_{i,i+1} \ne 0$ (9),
/// and $P H_0 = H$, $P G_0 = G$. The message names the failing entry.
pub fn check_assumption_1<C: Assumption1Of<f64> + ?Sized>(c: &C) -> Result<(), Error> {
    let (n, m) = (c.n_x(), c.n_y());
    if n == 0 {
        return Err(Error::NotApplicable("the backstepping paper's Theorem 1 needs at least one unactuated coordinate (n >= 1)".into()));
    }
    if m < n {
        return Err(Error::NotApplicable(format!(
            "the backstepping paper's Theorem 1 needs at least as many actuated as unactuated coordinates (m >= n); this plant has n = {n} unactuated and m = {m} actuated"
        )));
    }
    for w in sample_states(2 * n) {
        let (x, xd) = w.split_at(n);
        let mut d = vec![0.0; n * n];
        let mut h0 = vec![0.0; n * m];
        let mut g0 = vec![0.0; n * m];
        let mut hh = vec![0.0; n * m];
        let mut gg = vec![0.0; n * m];
        c.factor(x, xd, &mut d, &mut h0, &mut g0);
        c.coupling(x, xd, &mut hh);
        c.input_gain(x, xd, &mut gg);
        let at = || format!("at x = {x:?}, xdot = {xd:?}");
        if d.iter().chain(&h0).chain(&g0).chain(&hh).chain(&gg).any(|v| !v.is_finite()) {
            return Err(Error::NotApplicable(format!("the cascade form (P^-1, H0, G0, H, G) is not finite {}", at())));
        }
        let dscale = d.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let symmetric = (0..n).all(|i| (0..i).all(|j| (d[i * n + j] - d[j * n + i]).abs() <= STRUCT_TOL * dscale));
        if !symmetric || !is_positive_definite(&d, n, 1e-12) {
            return Err(Error::NotApplicable(format!(
                "Assumption 1 (the backstepping paper) needs P positive definite; P^-1 = {d:?} is not symmetric positive definite {}",
                at()
            )));
        }
        let hs = h0.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let gs = g0.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for i in 0..n {
            for j in 0..m {
                if j < i && h0[i * m + j].abs() > STRUCT_TOL * hs {
                    return Err(Error::NotApplicable(format!(
                        "Assumption 1 (8) needs H0 = P^-1 H upper triangular; H0[{i}][{j}] = {:e} {}",
                        h0[i * m + j],
                        at()
                    )));
                }
                if j <= i && g0[i * m + j].abs() > STRUCT_TOL * gs.max(hs) {
                    return Err(Error::NotApplicable(format!(
                        "Assumption 1 (9) needs G0 = P^-1 G strictly upper triangular; G0[{i}][{j}] = {:e} {}",
                        g0[i * m + j],
                        at()
                    )));
                }
            }
            if !(h0[i * m + i].abs() > STRUCT_TOL * hs) {
                return Err(Error::NotApplicable(format!(
                    "Assumption 1 (8) needs h_{{{0},{0}}} != 0 (H0[{1}][{1}] = {2:e} {3}): row {0} of (11) cannot pass y_{0} down the chain",
                    i + 1,
                    i,
                    h0[i * m + i],
                    at()
                )));
            }
            if i + 1 < n && !(g0[i * m + i + 1].abs() > STRUCT_TOL * gs.max(hs)) {
                return Err(Error::NotApplicable(format!(
                    "Assumption 1 (9) needs g_{{{0},{1}}} != 0 (G0[{2}][{0}] = {3:e} {4}): the triangulation (17) divides by it (for a flexible-joint robot: the link-rotor coupling m_{{{0},{1}}} of M2 must not vanish)",
                    i + 1,
                    i + 2,
                    i,
                    g0[i * m + i + 1],
                    at()
                )));
            }
        }
        // P H0 = H and P G0 = G, i.e. P^-1 H = H0, P^-1 G = G0
        for (name, full, fac, s) in [("H", &hh, &h0, hs), ("G", &gg, &g0, gs.max(hs))] {
            for i in 0..n {
                for j in 0..m {
                    let lhs: f64 = (0..n).map(|k| d[i * n + k] * full[k * m + j]).sum();
                    if (lhs - fac[i * m + j]).abs() > 1e-8 * (s + dscale * full.iter().fold(0.0f64, |a, v| a.max(v.abs()))) {
                        return Err(Error::NotApplicable(format!(
                            "the factor of Assumption 1 does not reproduce the cascade: (P^-1 {name})[{i}][{j}] = {lhs:e} but {name}0[{i}][{j}] = {:e} {}",
                            fac[i * m + j],
                            at()
                        )));
                    }
                }
            }
        }
    }
    Ok(())
}

/// A plant the cascade controllers can drive, known at compile time or
/// behind `dyn Plant`: its the backstepping paper's form (6)-(7) ([`Seed002Plant::Form`],
/// the linearization paper's class (4) is the same structure) and the map between its state
/// and the cascade state $w = [x, \dot x, y, \dot y]$.
///
/// Every [`CascadeForm`] that is `Clone + Debug` is one (the flexible-joint
/// robots, [`nrfl_models::cascade::Cascade`] of user functions), and so is
/// [`PlantCascade`], any `dyn Plant` that offers [`Plant::cascade_form`]: this
/// is how the scenario specs drive plants written outside nrfl.
pub trait Seed002Plant: Debug + Clone + Send + Sync + 'static {
    type Form: CascadeForm + ?Sized;
    fn form(&self) -> &Self::Form;
    /// The plant's state has $2(n + m)$ entries ($x$, $\dot x$, $y$, $\dot y$ in some order).
    fn n_plant_states(&self) -> usize {
        2 * (self.form().n_x() + self.form().n_y())
    }
    /// The plant has $m$ inputs.
    fn n_plant_inputs(&self) -> usize {
        self.form().n_y()
    }
    /// $w = [x, \dot x, y, \dot y]$ from the plant state.
    fn to_cascade(&self, state: &[f64], w: &mut [f64]) {
        self.form().to_cascade(state, w)
    }
    /// The plant state from $w$.
    fn from_cascade(&self, w: &[f64], state: &mut [f64]) {
        self.form().from_cascade(w, state)
    }
    /// The plant input that produces $\ddot y = u$ at `state`; `false` where there is none.
    fn plant_input(&self, state: &[f64], u: &[f64], out: &mut [f64]) -> bool {
        self.form().plant_input(state, u, out)
    }
}

impl<T: CascadeForm + Debug + Clone + 'static> Seed002Plant for T {
    type Form = T;
    fn form(&self) -> &T {
        self
    }
}

/// A `dyn Plant` that offers its cascade form ([`Plant::cascade_form`]),
/// checked once at construction.
#[derive(Debug, Clone)]
pub struct PlantCascade {
    plant: Box<dyn Plant>,
}

impl PlantCascade {
    /// `controller` names the controller for the error message of a plant without a cascade form.
    pub fn new(plant: &dyn Plant, controller: &str) -> Result<Self, Error> {
        match plant.cascade_form() {
            Some(f) if 2 * (f.n_x() + f.n_y()) == plant.n_states() && f.n_y() == plant.n_inputs() => {
                Ok(PlantCascade { plant: plant.clone_box() })
            }
            Some(f) => Err(Error::NotApplicable(format!(
                "the plant's cascade form has n = {}, m = {} but the plant {} states and {} inputs (need 2(n + m) and m)",
                f.n_x(),
                f.n_y(),
                plant.n_states(),
                plant.n_inputs()
            ))),
            None => Err(Error::NotApplicable(format!(
                "the `{controller}` controller needs a plant in the cascade form of the linearization paper's (4) / the backstepping paper's (6)-(7): this plant does not offer one (implement `Plant::cascade_form`, e.g. with `nrfl_models::flexible_joint!` for a flexible-joint robot)"
            ))),
        }
    }
}

impl Seed002Plant for PlantCascade {
    type Form = dyn CascadeForm;
    fn form(&self) -> &(dyn CascadeForm + 'static) {
        // Checked in `new`; a plant's capabilities do not change (`&self`, immutable).
        self.plant.cascade_form().expect("PlantCascade::new checked the cascade form")
    }
}

/// Integrator backstepping on the chain (20) of the backstepping paper's plant, applied
/// through the triangulating feedback (19) (and the plant's own partial
/// feedback (2), for mechanical plants).
#[derive(Debug, Clone)]
pub struct TriangularBackstepping<P: Seed002Plant, D: DesignFunctions = ZeroDesign> {
    plant: P,
    design: D,
    gains: Vec<f64>,
    scaled: bool,
    n: usize,
    m: usize,
    /// $s_k$ per level (1 when unscaled): the scale of the level's position.
    scale: Vec<f64>,
    /// $\sigma_j$ per first-order step ([`design::step_scales`]; positions and
    /// velocities of a level share $s_k$ when `omega` is 1).
    step_scale: Vec<f64>,
    /// The scaled couplings at the equilibrium (1 for the unit scaling).
    omega: f64,
    /// Whether `omega` and the gains come from the bandwidth design.
    bandwidth: bool,
    /// The planned path, if the run tracks one.
    path: Option<PathSpec>,
    /// $\bar a_k$: the couplings at the equilibrium.
    nominal: Vec<f64>,
    eq_cascade: Vec<f64>,
    eq_plant: Vec<f64>,
    /// The compiled laws ([`Tapes`]), traced at their first use: a family
    /// sweep's lanes trace the whole law with the plant instead
    /// ([`Controller::on_symbols`]).
    tapes: std::sync::OnceLock<Tapes>,
    /// Whether the plant's maps to the cascade and back trace ([`Controller::on_symbols`]).
    of_state: std::sync::OnceLock<bool>,
}

/// [`TriangularBackstepping`]'s tapes.
#[derive(Debug, Clone, Default)]
struct Tapes {
    /// The step-regulation chain input $w \mapsto v = \alpha_{2N}$ traced to a
    /// tape ([`crate::compiled`]; inputs the cascade state $w$), if the plant's
    /// form exists on symbols ([`CascadeForm::on_symbols`]); the jet code
    /// is the definition and the fallback.
    compiled: Option<CompiledLaw>,
    /// The whole step law (the chain input, (19) and the plant's input map) as
    /// one tape, if the plant's input map traces
    /// ([`CascadeForm::plant_input_on_symbols`]): of the plant state $x$ where
    /// the map to the cascade traces too ([`CascadeForm::to_cascade_on_symbols`];
    /// `torque_of_state`), else of $[w, x]$.
    compiled_torque: Option<CompiledLaw>,
    /// Whether `compiled_torque`'s inputs are the plant state alone: then the
    /// law is a straight-line program of the state ([`Controller::straight_line`]).
    torque_of_state: bool,
    /// The couplings $a_k$ of (20) as a tape of the plant state (with
    /// `torque_of_state`): the singular-surface monitor on lanes.
    compiled_couplings: Option<CompiledLaw>,
}

/// The planned path of a backstepping run ([`design`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSpec {
    pub horizon: Horizon,
    /// $\lVert\partial\tau/\partial v\rVert_\infty$ at the equilibrium (for the budget rule).
    pub input_gain: f64,
}

/// The default gain of every step: with it the backstepping paper's robot's transient peaks at
/// $|\tau_1| \approx 13$, $|\tau_2| \approx 120$ N m from the section 4 start (the same law as
/// [`super::flexjoint2::DEFAULT_GAIN`]; `tests/tests/seed002_triangular.rs` reports the peaks).
pub const DEFAULT_GAIN: f64 = 4.0;

/// The former default uniform gain (unit couplings) for a chain of `steps` first-order
/// steps: [`DEFAULT_GAIN`] up to 8 steps (n + m = 4); 8 beyond. The spec's default is now
/// the bandwidth design of [`design`]; `c = default_gain(steps)` restores this one. Measured (`seed002_triangular.rs::unit_coupling_gains_reach_the_equilibrium_with_bounded_excursions`):
/// on the 3-link arm (12 steps) from q11 offset by 0.01 rad, c = 4 swings the state up to
/// 250 away from the rest point with 2.7e3 N m peaks, c = 8 stays within 3.2 with 28 N m.
/// Longer chains amplify transients more (the map to z has coefficients ~(2c)^(2N-1)).
pub fn default_gain(steps: usize) -> f64 {
    if steps <= 8 { DEFAULT_GAIN } else { 8.0 }
}

fn derivative_series<S: Scalar>(a: &Jet<S>, order: usize) -> Jet<S> {
    let mut d = Jet::from_coeffs(&vec![S::zero(); order]);
    for k in 0..order - 1 {
        d.set_coeff(k, a.coeff(k + 1) * (k + 1) as f64);
    }
    d
}

impl<P: Seed002Plant> TriangularBackstepping<P, ZeroDesign> {
    /// With $\psi = \varphi = 0$.
    pub fn new(plant: P, gains: Vec<f64>, scaled: bool) -> Result<Self, Error> {
        Ok(Self::untraced(plant, gains, scaled)?.compile())
    }

    /// [`TriangularBackstepping::new`] without tracing the law, for a builder
    /// that changes the gains next ([`TriangularBackstepping::with_bandwidth`]
    /// traces then): a 3-link law takes milliseconds to trace, and a sweep over
    /// a plant parameter builds one per sample.
    fn untraced(plant: P, gains: Vec<f64>, scaled: bool) -> Result<Self, Error> {
        Self::untraced_with_design(plant, ZeroDesign, gains, scaled)
    }
}

impl<P: Seed002Plant, D: DesignFunctions> TriangularBackstepping<P, D> {
    /// Checks the plant's structure ([`check_assumption_1`]), the gains ($2(n + m)$,
    /// positive, finite), that the Taylor order fits a [`Jet`], and that the chain's
    /// couplings do not vanish at the equilibrium.
    pub fn with_design(plant: P, design: D, gains: Vec<f64>, scaled: bool) -> Result<Self, Error> {
        Ok(Self::untraced_with_design(plant, design, gains, scaled)?.compile())
    }

    /// [`TriangularBackstepping::with_design`] without tracing the law (see `untraced`).
    fn untraced_with_design(plant: P, design: D, gains: Vec<f64>, scaled: bool) -> Result<Self, Error> {
        let form = plant.form();
        check_assumption_1(form)?;
        let (n, m) = (form.n_x(), form.n_y());
        let ns = 2 * (n + m);
        if ns > JET_CAPACITY {
            return Err(Error::NotApplicable(format!(
                "the backstepping law differentiates its first virtual control {} times, more than a Jet holds ({}): at most n + m = {} coordinates",
                ns - 1,
                JET_CAPACITY - 1,
                JET_CAPACITY / 2
            )));
        }
        if gains.len() != ns {
            return Err(Error::Dimension { key: "controller.gains".into(), expected: ns, got: gains.len() });
        }
        for (i, &c) in gains.iter().enumerate() {
            if !(c.is_finite() && c > 0.0) {
                return Err(Error::invalid(format!("controller.gains[{i}]"), c, "backstepping gains must be positive and finite"));
            }
        }
        let big_n = n + m;
        // the rest point, top-down: pos_{k+1} = -b_k / a_k with everything at rest
        let mut xi = vec![0.0; ns];
        let mut w = vec![0.0; ns];
        for k in 0..big_n - 1 {
            cascade_from_chain(&xi, n, m, &mut w);
            let t = triangulate(form, &design, &w, 0.0);
            xi[2 * (k + 1)] = -t.offset[k] / t.coupling[k];
        }
        cascade_from_chain(&xi, n, m, &mut w);
        let t = triangulate(form, &design, &w, 0.0);
        let nominal: Vec<f64> = t.coupling.clone();
        if let Some(k) = nominal.iter().position(|a| !(a.is_finite() && *a != 0.0)) {
            return Err(Error::NotApplicable(format!(
                "the chain (20) is singular at its rest point: coupling {k} (level {:?} to {:?}) is {}",
                chain_order(n, m)[k],
                chain_order(n, m)[k + 1],
                nominal[k]
            )));
        }
        if xi.iter().any(|v| !v.is_finite()) {
            return Err(Error::NotApplicable(format!("the chain (20) has no finite rest point (got {xi:?})")));
        }
        let mut scale = vec![1.0; big_n];
        if scaled {
            for k in 1..big_n {
                scale[k] = scale[k - 1] * nominal[k - 1];
            }
        }
        let step_scale = scale.iter().flat_map(|s| [*s, *s]).collect();
        let mut eq_plant = vec![0.0; plant.n_plant_states()];
        plant.from_cascade(&w, &mut eq_plant);
        Ok(TriangularBackstepping {
            plant,
            design,
            gains,
            scaled,
            n,
            m,
            scale,
            step_scale,
            omega: 1.0,
            bandwidth: false,
            path: None,
            nominal,
            eq_cascade: w,
            eq_plant,
            tapes: std::sync::OnceLock::new(),
            of_state: std::sync::OnceLock::new(),
        })
    }

    /// Forgets the traced laws (the gains or scales changed): they are traced
    /// again at their next use ([`Self::tapes`]).
    fn compile(mut self) -> Self {
        self.tapes = std::sync::OnceLock::new();
        self
    }

    /// The compiled laws, traced at the first call: the step-regulation chain
    /// input $w \mapsto v$ once, at the equilibrium (the tape holds for every
    /// state: the code does not branch on values), if the plant's form exists
    /// on symbols; else the jet code stays.
    fn tapes(&self) -> &Tapes {
        self.tapes.get_or_init(|| self.trace_tapes())
    }

    fn trace_tapes(&self) -> Tapes {
        let mut tapes = Tapes::default();
        let Some(form) = self.plant.form().on_symbols() else { return tapes };
        let (n, m) = (self.n, self.m);
        let ns = 2 * (n + m);
        let v_of = |w: &[Sym]| {
            let zero = Jet::from_coeffs(&vec![Sym::zero(); ns]);
            self.alpha_recursion(form, &chain_from_cascade(w, n, m), zero, zero).1
        };
        let chain_input = CompiledLaw::trace(&self.eq_cascade, |w| vec![v_of(w)]);
        let m_in = self.plant.n_plant_inputs();
        let torque = |w: &[Sym], x: &[Sym]| {
            let t = triangulate(form, &self.design, w, v_of(w));
            let mut tau = vec![Sym::zero(); m_in];
            // not available: no outputs, and the tape is dropped below
            if self.plant.form().plant_input_on_symbols(x, &t.u, &mut tau) { tau } else { Vec::new() }
        };
        // w from x on symbols too (a reordering): one tape of the plant state
        let cascade_of = |x: &[Sym]| {
            let mut w = vec![Sym::zero(); ns];
            self.plant.form().to_cascade_on_symbols(x, &mut w).then_some(w)
        };
        let whole_of_state = CompiledLaw::trace(&self.eq_plant, |x| cascade_of(x).map_or_else(Vec::new, |w| torque(&w, x)));
        let whole = match whole_of_state.filter(|l| l.n_outputs() == m_in && m_in > 0) {
            Some(law) => {
                tapes.torque_of_state = true;
                let couplings = CompiledLaw::trace(&self.eq_plant, |x| {
                    cascade_of(x).map_or_else(Vec::new, |w| triangulate(form, &self.design, &w, Sym::zero()).coupling)
                });
                tapes.compiled_couplings = couplings.filter(|l| l.n_outputs() == self.nominal.len());
                Some(law)
            }
            // else the whole law of [w, x]: w for the chain, x for the plant's input map
            None => {
                let at = [self.eq_cascade.as_slice(), self.eq_plant.as_slice()].concat();
                CompiledLaw::trace(&at, |wx| {
                    let (w, x) = wx.split_at(ns);
                    torque(w, x)
                })
            }
        };
        tapes.compiled = chain_input;
        tapes.compiled_torque = whole.filter(|l| l.n_outputs() == m_in && m_in > 0);
        tapes.torque_of_state &= tapes.compiled_torque.is_some();
        tapes
    }

    /// Whether the plant's maps to the cascade and to its inputs exist on
    /// symbols (a trace of the two maps alone, once): then the whole step law
    /// is generic code of the plant state.
    fn law_of_state_traces(&self) -> bool {
        *self.of_state.get_or_init(|| {
            let form = self.plant.form();
            if form.on_symbols().is_none() || self.plant.n_plant_inputs() == 0 {
                return false;
            }
            let ok = std::cell::Cell::new(false);
            let traced = nrfl_core::trace::trace(&self.eq_plant, |x| {
                let mut w = vec![Sym::zero(); 2 * (self.n + self.m)];
                let mut tau = vec![Sym::zero(); self.plant.n_plant_inputs()];
                let u = vec![Sym::zero(); self.plant.n_plant_inputs().max(self.m)];
                ok.set(form.to_cascade_on_symbols(x, &mut w) && form.plant_input_on_symbols(x, &u[..self.m], &mut tau));
                [w, tau].concat()
            });
            traced.is_ok() && ok.get()
        })
    }

    /// The whole step law on symbols, of the plant state (what the whole
    /// compiled law traces), `false` where the plant's maps do not trace.
    fn torque_on_symbols(&self, x: &[Sym], tau: &mut [Sym]) -> bool {
        let Some(form) = self.plant.form().on_symbols() else { return false };
        let (n, m) = (self.n, self.m);
        let ns = 2 * (n + m);
        let mut w = vec![Sym::zero(); ns];
        if !self.plant.form().to_cascade_on_symbols(x, &mut w) {
            return false;
        }
        let zero = Jet::from_coeffs(&vec![Sym::zero(); ns]);
        let v = self.alpha_recursion(form, &chain_from_cascade(&w, n, m), zero, zero).1;
        let t = triangulate(form, &self.design, &w, v);
        self.plant.form().plant_input_on_symbols(x, &t.u, tau)
    }

    /// The whole compiled step law ($[w, x] \mapsto \tau$; `None` if the plant's
    /// input map does not trace).
    pub fn compiled_torque(&self) -> Option<&CompiledLaw> {
        self.tapes().compiled_torque.as_ref()
    }

    /// The step-regulation torque by the compiled chain input and the `f64`
    /// input map (the definition the whole compiled law is checked against).
    pub fn torque_by_parts(&self, state: &[f64]) -> Vec<f64> {
        let v = match &self.tapes().compiled {
            Some(law) => {
                let mut v = [0.0];
                law.eval(&self.cascade_state(state), &mut v);
                v[0]
            }
            None => self.v_by_jets(state),
        };
        self.inputs_for_v(state, v).1
    }

    /// `[w, x]` for the whole compiled law, in `buf` (length $2(n + m)$ + the plant's states).
    fn whole_inputs(&self, x: &[f64], buf: &mut [f64]) {
        let ns = 2 * (self.n + self.m);
        self.plant.to_cascade(x, &mut buf[..ns]);
        let nx = buf.len() - ns;
        buf[ns..].copy_from_slice(&x[..nx]);
    }

    /// The compiled chain input ($w \mapsto v$; `None` if the plant's form does not trace).
    pub fn compiled(&self) -> Option<&CompiledLaw> {
        self.tapes().compiled.as_ref()
    }

    /// The step-regulation chain input $v$ by the jet code itself (the
    /// definition the compiled law is checked against).
    pub fn v_by_jets(&self, state: &[f64]) -> f64 {
        let ns = 2 * (self.n + self.m);
        let zero = Jet::from_coeffs(&vec![0.0; ns]);
        self.alpha_recursion(self.plant.form(), &self.chain_state(state), zero, zero).1
    }

    /// The first-order couplings $\bar A_j$ at the equilibrium, $2N - 1$ of them
    /// (1 from a position to its velocity, $\bar a_k$ from a velocity to the next level).
    pub fn step_couplings(&self) -> Vec<f64> {
        let mut a = Vec::with_capacity(2 * (self.n + self.m) - 1);
        for &ak in &self.nominal {
            a.push(1.0);
            a.push(ak);
        }
        a.push(1.0);
        a
    }

    /// The bandwidth design of [`design`]: every scaled coupling $\omega$ at the
    /// equilibrium (default: [`design::bandwidth`] of the chain), gains $\gamma\omega$.
    pub fn with_bandwidth(mut self, omega: Option<f64>, gamma: f64) -> Result<Self, Error> {
        let w = omega.unwrap_or_else(|| design::bandwidth(&self.step_couplings()));
        design::check_bandwidth(w, gamma)?;
        self.step_scale = design::step_scales(&self.step_couplings(), w);
        self.scale = self.step_scale.iter().step_by(2).copied().collect();
        self.scaled = true;
        self.bandwidth = true;
        self.omega = w;
        self.gains = vec![gamma * w; self.gains.len()];
        Ok(self.compile())
    }

    /// Track a planned path ([`design`]) from the run's start instead of a step.
    pub fn with_path(mut self, horizon: Horizon) -> Result<Self, Error> {
        let horizon = horizon.check()?;
        // the input gain d tau / d v at the equilibrium, by a central difference (the
        // torque is affine in v: exact up to rounding)
        let tau_of = |v: f64| self.inputs_for_v(&self.eq_plant, v).1;
        let (tp, tm) = (tau_of(1.0), tau_of(-1.0));
        let input_gain = tp.iter().zip(&tm).map(|(a, b)| (0.5 * (a - b)).abs()).fold(0.0, f64::max);
        if !(input_gain.is_finite() && input_gain > 0.0) {
            return Err(Error::NotApplicable(format!(
                "the plant's input does not reach the chain input v at the equilibrium (d tau / d v = {input_gain})"
            )));
        }
        self.path = Some(PathSpec { horizon, input_gain });
        Ok(self)
    }

    /// The bandwidth $\omega$ (1 for the unit scaling).
    pub fn omega(&self) -> f64 {
        self.omega
    }

    /// The couplings $G_1..G_{2N-1}$ of the error dynamics at the equilibrium (as in
    /// [`Self::z_and_v_at`]): $\omega$ from a position to its velocity, and from a
    /// velocity to the next level $\omega$ when scaled, $\bar a_k$ when not.
    pub fn error_couplings(&self) -> Vec<f64> {
        let mut g = Vec::with_capacity(2 * (self.n + self.m) - 1);
        for &ak in &self.nominal {
            g.push(self.omega);
            g.push(if self.scaled { self.omega } else { ak });
        }
        g.push(self.omega);
        g
    }

    /// The planned path, if any.
    pub fn path(&self) -> Option<&PathSpec> {
        self.path.as_ref()
    }

    /// The run's start mode: latches the path from the start `state` at `t0` (step regulation: mode 0).
    pub fn start_mode(&self, t0: f64, state: &[f64]) -> Mode {
        let Some(p) = &self.path else { return Mode::default() };
        let taylor = self.start_taylor(state);
        let rest = self.rest_value();
        let horizon = match p.horizon {
            Horizon::Fixed(t) => t,
            Horizon::Budget(b) => {
                let prod: f64 = self.step_couplings().iter().product();
                design::horizon_for_budget(&taylor, rest, p.input_gain / prod.abs(), b)
            }
            Horizon::LeastPeak => design::shortest_horizon_scan(|t| design::predicted_peak_top_derivative(&taylor, rest, t), 0.0),
        };
        design::path_mode(t0, horizon, &design::path_coefficients(&taylor, rest, horizon))
    }

    /// The rest value of the chain's first coordinate.
    fn rest_value(&self) -> f64 {
        chain_from_cascade(&self.eq_cascade, self.n, self.m)[0]
    }

    /// The start's Taylor coefficients $\xi_1^{(k)}(t_0)/k!$, $k < 2N$.
    pub fn start_taylor(&self, state: &[f64]) -> Vec<f64> {
        let xi = self.flow_series(state);
        (0..2 * (self.n + self.m)).map(|k| xi[0].coeff(k)).collect()
    }

    pub fn plant(&self) -> &P {
        &self.plant
    }
    pub fn gains(&self) -> &[f64] {
        &self.gains
    }
    pub fn is_scaled(&self) -> bool {
        self.scaled
    }
    /// $(n, m)$.
    pub fn dims(&self) -> (usize, usize) {
        (self.n, self.m)
    }
    /// The scale $s_k$ of each chain level (all 1 when unscaled).
    pub fn scales(&self) -> &[f64] {
        &self.scale
    }
    /// The couplings $\bar a_k$ of (20) at the equilibrium.
    pub fn nominal_couplings(&self) -> &[f64] {
        &self.nominal
    }
    /// The closed-loop equilibrium ($z = 0$) as a plant state.
    pub fn equilibrium_state(&self) -> &[f64] {
        &self.eq_plant
    }
    /// The same as a cascade state $[x, \dot x, y, \dot y]$.
    pub fn equilibrium_cascade(&self) -> &[f64] {
        &self.eq_cascade
    }

    /// The cascade state of a plant state.
    pub fn cascade_state(&self, state: &[f64]) -> Vec<f64> {
        let mut w = vec![0.0; 2 * (self.n + self.m)];
        self.plant.to_cascade(state, &mut w);
        w
    }

    /// The chain coordinates $\xi$ of (20) (unscaled) at a plant state.
    pub fn chain_state(&self, state: &[f64]) -> Vec<f64> {
        chain_from_cascade(&self.cascade_state(state), self.n, self.m)
    }

    /// Theorem 1's feedback and chain at a plant state, for chain input $v$.
    pub fn triangulation(&self, state: &[f64], v: f64) -> Triangulation<f64> {
        triangulate(self.plant.form(), &self.design, &self.cascade_state(state), v)
    }

    /// The singular-surface distance of couplings $a_k$: $\min_k |a_k/\bar a_k|$ (0 if NaN).
    fn coupling_distance(&self, coupling: &[f64]) -> f64 {
        let d = coupling.iter().zip(&self.nominal).map(|(a, n)| (a / n).abs()).fold(f64::INFINITY, f64::min);
        if d.is_nan() { 0.0 } else { d }
    }

    /// The right-hand side of the chain (20), $\dot\xi$, at a plant state for input $v$.
    pub fn chain_rhs(&self, state: &[f64], v: f64) -> Vec<f64> {
        let xi = self.chain_state(state);
        let t = self.triangulation(state, v);
        let big_n = self.n + self.m;
        let mut out = vec![0.0; 2 * big_n];
        for k in 0..big_n {
            out[2 * k] = xi[2 * k + 1];
            out[2 * k + 1] = if k + 1 < big_n { t.coupling[k] * xi[2 * k + 2] + t.offset[k] } else { v };
        }
        out
    }

    /// $\dot\xi$ of (20) on jets with $v = 0$ (the last velocity held), over
    /// any coefficient scalar (`f64`, or the tracing scalar through [`CascadeForm::on_symbols`]).
    fn chain_field_jets<S: Scalar, F: Assumption1Of<Jet<S>> + ?Sized>(
        &self,
        form: &F,
        xi: &[Jet<S>],
        w: &mut [Jet<S>],
    ) -> (Vec<Jet<S>>, Triangulation<Jet<S>>) {
        let big_n = self.n + self.m;
        cascade_from_chain(xi, self.n, self.m, w);
        let t = triangulate(form, &self.design, w, Jet::constant(S::zero()));
        let mut out = vec![Jet::constant(S::zero()); 2 * big_n];
        for k in 0..big_n {
            out[2 * k] = xi[2 * k + 1];
            if k + 1 < big_n {
                out[2 * k + 1] = t.coupling[k] * xi[2 * k + 2] + t.offset[k];
            }
        }
        (out, t)
    }

    /// The chain's flow from the plant state with $v = 0$ as series (exact to order $2N - 1$).
    fn flow_series(&self, state: &[f64]) -> Vec<Jet> {
        self.flow_series_from(self.plant.form(), &self.chain_state(state))
    }

    /// The chain's flow from the chain state `xi0` with $v = 0$, any coefficient scalar.
    fn flow_series_from<S: Scalar, F: Assumption1Of<Jet<S>> + ?Sized>(&self, form: &F, xi0: &[S]) -> Vec<Jet<S>> {
        let ns = 2 * (self.n + self.m);
        let order = ns;
        let zero = Jet::from_coeffs(&vec![S::zero(); order]);
        let mut xi: Vec<Jet<S>> = xi0
            .iter()
            .map(|&v| {
                let mut j = zero;
                j.set_coeff(0, v);
                j
            })
            .collect();
        let mut w = vec![zero; ns];
        // Picard: after k sweeps the orders <= k of the flow are exact. Sweep s
        // needs the series to order s only (truncated series arithmetic: coefficient
        // k depends on coefficients <= k, by the same operations at any length), so
        // it runs on jets cut to s + 1 coefficients, never fewer than 2 (a length-1
        // jet multiplies as a constant, whose zeros could differ in sign): about a
        // third of the coefficient products at order 12, the same bits.
        for s in 0..order - 1 {
            let len = (s + 1).max(2);
            let cut: Vec<Jet<S>> = xi.iter().map(|j| Jet::from_coeffs(&j.coeffs()[..len])).collect();
            let (f, _) = self.chain_field_jets(form, &cut, &mut w);
            for i in 0..ns - 1 {
                for k in 0..len {
                    xi[i].set_coeff(k + 1, f[i].coeff(k) / (k + 1) as f64);
                }
            }
        }
        xi
    }

    /// $z_1..z_{2N}$ and $v = \alpha_{2N}$ at a plant state (step regulation).
    pub fn z_and_v(&self, state: &[f64]) -> (Vec<f64>, f64) {
        self.z_and_v_at(0.0, state, &Mode::default())
    }

    /// $z_1..z_{2N}$ and $v = \alpha_{2N}$ at time `t` in `mode`: relative to the
    /// mode's planned path, if it latched one ([`design`]), else to the rest point.
    pub fn z_and_v_at(&self, t: f64, state: &[f64], mode: &Mode) -> (Vec<f64>, f64) {
        let ns = 2 * (self.n + self.m);
        let order = ns;
        let zero = Jet::from_coeffs(&vec![0.0; order]);
        // alpha_0: the planned path (scaled by sigma_1 = 1), with its own derivative
        let (mut alpha, mut alpha_dot) = (zero, zero);
        if let Some((t0, horizon, q)) = design::latched_path(mode, ns) {
            let r = design::reference_jet(q, self.rest_value(), t0, horizon, t, order + 1);
            alpha_dot = derivative_series(&r, order + 1);
            alpha = Jet::from_coeffs(&r.coeffs()[..order.min(r.len())]);
        }
        self.alpha_recursion(self.plant.form(), &self.chain_state(state), alpha, alpha_dot)
    }

    /// The recursion $z_j = \tilde\xi_j - \alpha_{j-1}$,
    /// $\alpha_j = G_j^{-1}(-c_j z_j - F_j + \dot\alpha_{j-1} - G_{j-1}z_{j-1})$ on the
    /// flow series from the chain state `xi0`, from $\alpha_0$ and $\dot\alpha_0$ (zero,
    /// or the planned path and its rate); any coefficient scalar, no branch on a value.
    fn alpha_recursion<S: Scalar, F: Assumption1Of<Jet<S>> + ?Sized>(
        &self,
        form: &F,
        xi0: &[S],
        alpha0: Jet<S>,
        alpha0_dot: Jet<S>,
    ) -> (Vec<S>, S) {
        let big_n = self.n + self.m;
        let ns = 2 * big_n;
        let order = ns;
        let zero = Jet::from_coeffs(&vec![S::zero(); order]);
        let xi = self.flow_series_from(form, xi0);
        let mut w = vec![zero; ns];
        let (_, t_chain) = self.chain_field_jets(form, &xi, &mut w);
        // the scaled first-order chain: xi~_j' = F_j + G_j xi~_{j+1}
        let mut xs = Vec::with_capacity(ns);
        let mut ff = Vec::with_capacity(ns);
        let mut gg = Vec::with_capacity(ns);
        let sg = &self.step_scale;
        for k in 0..big_n {
            xs.push(xi[2 * k] * sg[2 * k]);
            xs.push(xi[2 * k + 1] * sg[2 * k + 1]);
            ff.push(Jet::constant(S::zero()));
            gg.push(Jet::constant(S::cst(self.omega)));
            if k + 1 < big_n {
                ff.push(t_chain.offset[k] * sg[2 * k + 1]);
                gg.push(if self.scaled { t_chain.coupling[k] / self.nominal[k] * self.omega } else { t_chain.coupling[k] });
            } else {
                ff.push(Jet::constant(S::zero()));
                gg.push(Jet::constant(S::cst(sg[2 * k + 1])));
            }
        }
        let mut alpha = alpha0;
        let mut z = vec![zero; ns];
        for j in 0..ns {
            z[j] = xs[j] - alpha;
            let da = if j == 0 { alpha0_dot } else { derivative_series(&alpha, order) };
            let mut next = -ff[j] + da - z[j] * self.gains[j];
            if j > 0 {
                next -= gg[j - 1] * z[j - 1];
            }
            alpha = next / gg[j];
        }
        (z.iter().map(|z| z.coeff(0)).collect(), alpha.coeff(0))
    }

    /// The backstepping coordinates $z$ at a plant state.
    pub fn z(&self, state: &[f64]) -> Vec<f64> {
        self.z_and_v(state).0
    }

    /// The chain input $v = \alpha_{2N}$.
    pub fn v(&self, state: &[f64]) -> f64 {
        self.z_and_v(state).1
    }

    /// The Lyapunov function $V = \frac12\sum_j z_j^2$; along the closed loop
    /// $\dot V = -\sum_j c_j z_j^2 \le -2\min_j c_j\,V$.
    pub fn lyapunov(&self, state: &[f64]) -> f64 {
        0.5 * self.z(state).iter().map(|z| z * z).sum::<f64>()
    }

    /// $\dot V = -\sum_j c_j z_j^2$ at a plant state (the design's claim, for checks).
    pub fn lyapunov_rate(&self, state: &[f64]) -> f64 {
        -self.z(state).iter().zip(&self.gains).map(|(z, c)| c * z * z).sum::<f64>()
    }

    /// The cascade input $u$ of (19) and the plant input it takes, at a plant state (step regulation).
    pub fn inputs(&self, state: &[f64]) -> (Vec<f64>, Vec<f64>) {
        self.inputs_for_v(state, self.v(state))
    }

    /// The same at time `t` in `mode` (tracking the mode's path, if any).
    pub fn inputs_at(&self, t: f64, state: &[f64], mode: &Mode) -> (Vec<f64>, Vec<f64>) {
        self.inputs_for_v(state, self.z_and_v_at(t, state, mode).1)
    }

    /// $u$ of (19) and the plant input for chain input $v$.
    pub fn inputs_for_v(&self, state: &[f64], v: f64) -> (Vec<f64>, Vec<f64>) {
        let u = self.triangulation(state, v).u;
        let mut tau = vec![f64::NAN; self.plant.n_plant_inputs()];
        if !self.plant.plant_input(state, &u, &mut tau) {
            tau.fill(f64::NAN);
        }
        (u, tau)
    }
}

impl<P: Seed002Plant, D: DesignFunctions> Control<f64> for TriangularBackstepping<P, D> {
    fn control(&self, t: f64, x: &[f64], mode: &Mode, u: &mut [f64]) {
        if let Some(law) = &self.tapes().compiled_torque
            && mode.id != design::MODE_PATH
        {
            let len = 2 * (self.n + self.m) + self.plant.n_plant_states();
            let m_in = self.plant.n_plant_inputs();
            if self.tapes().torque_of_state {
                law.eval(&x[..self.plant.n_plant_states()], &mut u[..m_in]);
                return;
            }
            nrfl_core::linalg::with_scratch(len, |buf: &mut [f64]| {
                self.whole_inputs(x, buf);
                law.eval(buf, &mut u[..m_in]);
            });
            return;
        }
        let tau = match &self.tapes().compiled {
            Some(law) if mode.id != design::MODE_PATH => {
                let mut v = [0.0];
                law.eval(&self.cascade_state(x), &mut v);
                self.inputs_for_v(x, v[0]).1
            }
            _ => self.inputs_at(t, x, mode).1,
        };
        u[..tau.len()].copy_from_slice(&tau);
    }
}

/// The whole compiled step law on lanes ([`Controller::on_lanes`] offers it only
/// without a path): each lane's $[w, x]$ assembled as on `f64`, one tape for all.
/// The whole step law on symbols ([`Controller::on_symbols`]): what the whole
/// compiled law traces, for a sweep to trace it with the plant.
impl<P: Seed002Plant, D: DesignFunctions> Control<Sym> for TriangularBackstepping<P, D> {
    fn control(&self, _t: f64, x: &[Sym], _mode: &Mode, u: &mut [Sym]) {
        let m_in = self.plant.n_plant_inputs();
        // offered only where the maps trace (`law_of_state_traces`)
        self.torque_on_symbols(x, &mut u[..m_in]);
    }
}

impl<P: Seed002Plant, D: DesignFunctions> Control<nrfl_core::Batch> for TriangularBackstepping<P, D> {
    fn control(&self, _t: f64, x: &[nrfl_core::Batch], _mode: &Mode, u: &mut [nrfl_core::Batch]) {
        let Some(law) = &self.tapes().compiled_torque else {
            u.fill(nrfl_core::Batch::splat(f64::NAN));
            return;
        };
        let m_in = self.plant.n_plant_inputs();
        if self.tapes().torque_of_state {
            law.eval_lanes(&x[..self.plant.n_plant_states()], &mut u[..m_in]);
            return;
        }
        let len = 2 * (self.n + self.m) + self.plant.n_plant_states();
        law.eval_lanes_assembled(x, len, |xl, buf| self.whole_inputs(xl, buf), &mut u[..m_in]);
    }
}

impl<P: Seed002Plant, D: DesignFunctions> Controller for TriangularBackstepping<P, D> {
    fn n_states(&self) -> usize {
        self.plant.n_plant_states()
    }
    fn n_inputs(&self) -> usize {
        self.plant.n_plant_inputs()
    }
    fn equilibrium(&self) -> Option<Vec<f64>> {
        Some(self.eq_plant.clone())
    }
    fn singular_surface(&self) -> Option<&dyn SingularSurface> {
        Some(self)
    }
    fn coordinates(&self) -> Option<&dyn Coordinates> {
        Some(self)
    }
    /// The whole compiled step law, time-invariant and branch-free: sweeps batch it.
    fn on_lanes(&self) -> Option<&dyn Control<nrfl_core::Batch>> {
        (self.path.is_none() && self.tapes().compiled_torque.is_some()).then_some(self as &dyn Control<nrfl_core::Batch>)
    }
    fn switching(&self) -> Option<&dyn Switching> {
        self.path.as_ref().map(|_| self as &dyn Switching)
    }
    /// The whole step law as a tape of the plant state (where the plant's map
    /// to the cascade traces): sweeps trace it with the plant into one closed loop.
    fn straight_line(&self) -> Option<nrfl_core::StraightLine<'_>> {
        let t = self.tapes();
        let law = t.compiled_torque.as_ref().filter(|_| self.path.is_none() && t.torque_of_state)?;
        Some(nrfl_core::StraightLine { tape: law.tape(), fixed: &[] })
    }
    /// The whole step law on symbols, where the plant's maps trace (without a path).
    fn on_symbols(&self) -> Option<&dyn Control<Sym>> {
        (self.path.is_none() && self.law_of_state_traces()).then_some(self as &dyn Control<Sym>)
    }
    fn gain_design(&self) -> Option<nrfl_core::design::GainDesign> {
        design::gain_design(self.bandwidth.then_some(self.omega), &self.gains, &self.error_couplings())
    }
}

design::path_switching!(<P: Seed002Plant, D: DesignFunctions> for TriangularBackstepping<P, D>);

impl<P: Seed002Plant, D: DesignFunctions> SingularSurface for TriangularBackstepping<P, D> {
    /// Where a coupling $a_k$ of (20) ($l$ or an $e_k$) vanishes the law divides
    /// by zero: the distance is $\min_k |a_k / \bar a_k|$ (1 for constant couplings).
    fn singular(&self, _t: f64, x: &[f64], _mode: &Mode) -> Option<Singular> {
        let t = self.triangulation(x, 0.0);
        Some(Singular { value: self.coupling_distance(&t.coupling), surface: "a coupling l or e_k of the chain (20) is 0" })
    }
    /// The couplings by their tape on lanes, then `Self::coupling_distance`
    /// lane by lane: each lane the `f64` value, bit for bit.
    fn singular_lanes(&self, x: &[nrfl_core::Batch], _mode: &Mode) -> Option<nrfl_core::Batch> {
        use nrfl_core::linalg::with_scratch;
        let law = self.tapes().compiled_couplings.as_ref()?;
        let k = self.nominal.len();
        let mut out = nrfl_core::Batch::splat(0.0);
        with_scratch(k, |a: &mut [nrfl_core::Batch]| {
            law.eval_lanes(&x[..self.plant.n_plant_states()], a);
            with_scratch(k, |lane: &mut [f64]| {
                for (l, o) in out.0.iter_mut().enumerate() {
                    for (v, a) in lane.iter_mut().zip(a.iter()) {
                        *v = a.0[l];
                    }
                    *o = self.coupling_distance(lane);
                }
            });
        });
        Some(out)
    }
}

impl<P: Seed002Plant, D: DesignFunctions> Coordinates for TriangularBackstepping<P, D> {
    fn names(&self) -> Vec<String> {
        let mut v: Vec<String> = (1..=2 * (self.n + self.m)).map(|i| format!("z{i}")).collect();
        v.push("V".into());
        v
    }
    fn transform(&self, x: &[f64], out: &mut [f64]) {
        let z = self.z(x);
        out[..z.len()].copy_from_slice(&z);
        out[z.len()] = 0.5 * z.iter().map(|z| z * z).sum::<f64>();
    }
}

/// Scenario form: `type = "triangular-backstepping"`.
///
/// - Default (no `c`, no `gains`): the bandwidth design of [`design`]: every
///   scaled coupling $\omega$ at the equilibrium (`omega`, default the chain's
///   [`design::bandwidth`]), gains $\gamma\omega$ (`gamma`, default
///   [`design::DEFAULT_GAMMA`]), step regulation.
/// - `gains` ($2(n + m)$ values, one per step, top of the chain first) or one `c`
///   for all: the former design, unit couplings (`scaled`, default true).
/// - Either design with `regulation = "path"`: track a planned path whose
///   horizon is `horizon` seconds or the shortest that keeps the predicted
///   feedforward within `torque_budget` (default [`DEFAULT_TORQUE_BUDGET`]).
///   Opt-in: measured, it does not beat the step on spring-loaded starts (see [`design`]).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriangularBacksteppingSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gains: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scaled: Option<bool>,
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

impl TriangularBacksteppingSpec {
    /// The gains for a chain of `steps` first-order steps, if given by `c` or `gains`
    /// (`None`: the bandwidth design).
    pub fn gains(&self, steps: usize) -> Result<Option<Vec<f64>>, Error> {
        match (&self.gains, self.c) {
            (Some(_), Some(c)) => Err(Error::invalid("controller.c", c, "give either `gains` or `c`, not both")),
            (Some(g), None) => {
                if g.len() != steps {
                    return Err(Error::Dimension { key: "controller.gains".into(), expected: steps, got: g.len() });
                }
                Ok(Some(g.clone()))
            }
            (None, Some(c)) => {
                if !(c.is_finite() && c > 0.0) {
                    return Err(Error::invalid("controller.c", c, "the backstepping gain must be positive and finite"));
                }
                Ok(Some(vec![c; steps]))
            }
            (None, None) => Ok(None),
        }
    }

    fn build_for<P: Seed002Plant>(&self, p: &P) -> Result<Box<dyn Controller>, Error> {
        let (n, m) = (p.form().n_x(), p.form().n_y());
        let steps = 2 * (n + m);
        let given = self.gains(steps)?;
        let bandwidth = given.is_none();
        let path = design::check_design_keys(!bandwidth, self.omega, self.gamma, self.regulation, self.horizon, self.torque_budget)?;
        if bandwidth && self.scaled == Some(false) {
            return Err(Error::invalid(
                "controller.scaled",
                0.0,
                "the bandwidth design scales the chain: `scaled = false` needs `c` or `gains`",
            ));
        }
        let c = TriangularBackstepping::untraced(p.clone(), given.unwrap_or_else(|| vec![1.0; steps]), self.scaled.unwrap_or(true))?;
        // traced once, with the final gains
        let mut c = if bandwidth { c.with_bandwidth(self.omega, self.gamma.unwrap_or(design::DEFAULT_GAMMA))? } else { c.compile() };
        if let Some(h) = path {
            c = c.with_path(h)?;
        }
        Ok(Box::new(c))
    }
}

#[typetag::serde(name = "triangular-backstepping")]
impl nrfl_core::ControllerSpec for TriangularBacksteppingSpec {
    fn build(&self, plant: &dyn Plant) -> Result<Box<dyn Controller>, Error> {
        plant.validate()?;
        self.build_for(&PlantCascade::new(plant, "triangular-backstepping")?)
    }
}
