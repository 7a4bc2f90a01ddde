//! The backstepping paper, Theorem 1, generic: the triangulating feedback (10), (17)-(19),
//! the chain (20) and backstepping on it (`backstepping::triangular`),
//! checked against the 2-link closed forms of section 4, (28)-(33), against
//! the true plant dynamics, and in closed loop.

use std::f64::consts::PI;

use nrfl_controllers::backstepping::flexjoint2::{self as fj2, FlexJoint2Backstepping};
use nrfl_controllers::backstepping::triangular::{
    DEFAULT_GAIN, PlantCascade, Seed002Plant, TriangularBackstepping, ZeroDesign, chain_from_cascade, check_assumption_1, default_gain,
    triangulate,
};
use nrfl_core::mechanics::MechanicsOf;
use nrfl_core::{Batch, Control, Controller, ControllerSpec, Dims, Dynamics, Error, LANES, Lanes, Mode, Plant, Scalar};
use nrfl_models::cascade::{Assumption1Of, Cascade, CascadeDims, CascadeOf};
use nrfl_models::{FlexJoint, FlexJoint2, PprRobot};
use nrfl_sim::{Outcome, SimConfig, SimProblem, simulate};
use nrfl_tests::Rng;
use serde::{Deserialize, Serialize};

// ---------------------------------------------------------------------------
// plants

fn arm(n: usize, gravity: f64) -> FlexJoint {
    nrfl_tests::planar_arm(n, gravity)
}

/// A made-up cascade (6)-(7) with $n = 2$ and $m$ columns, in the class of
/// Theorem 1 when `h21 = 0` and `g12 != 0`: state-dependent $P^{-1}$ (full),
/// $H_0$, $G_0$, so the couplings $l$, $e_2$ of (20) vary with the state, and
/// (for $m > n$) $g_{1,3}, g_{1,4}, g_{2,3}, g_{2,4} \ne 0$ so (10) feeds every row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Toy {
    m: usize,
    /// $H_0[2][1]$: must be 0 (upper triangular).
    h21: f64,
    /// Scales $g_{1,2}$: must be nonzero.
    g12: f64,
}

impl Toy {
    fn good(m: usize) -> Toy {
        Toy { m, h21: 0.0, g12: 1.0 }
    }
    fn p_inv<S: Scalar>(&self, x: &[S]) -> [S; 4] {
        let a = x[0].cos() * 0.5 + 2.0;
        let b = x[1].sin() * 0.3;
        [a, b, b, S::cst(1.5)]
    }
    fn h0<S: Scalar>(&self, x: &[S], out: &mut [S]) {
        let m = self.m;
        let r0 = [S::one(), x[0].sin() * 0.2, S::cst(0.1), S::cst(0.3)];
        let r1 = [S::cst(self.h21), x[1].cos() * 0.5 + 2.0, x[0] * 0.2, S::cst(0.1)];
        out[..m].copy_from_slice(&r0[..m]);
        out[m..2 * m].copy_from_slice(&r1[..m]);
    }
    fn g0<S: Scalar>(&self, x: &[S], out: &mut [S]) {
        let m = self.m;
        let r0 = [S::zero(), -(x[0].cos() * 0.2 + 1.0) * self.g12, S::cst(0.4), x[1].cos() * 0.2];
        let r1 = [S::zero(), S::zero(), S::cst(0.5), S::cst(-0.3)];
        out[..m].copy_from_slice(&r0[..m]);
        out[m..2 * m].copy_from_slice(&r1[..m]);
    }
    /// $P A$ for a $2 \times m$ matrix $A$ ($P = (P^{-1})^{-1}$ by Cramer's rule).
    fn apply_p<S: Scalar>(&self, x: &[S], a: &mut [S]) {
        let [p, q, _, r] = self.p_inv(x);
        let det = p * r - q * q;
        let m = self.m;
        for j in 0..m {
            let (a0, a1) = (a[j], a[m + j]);
            a[j] = (r * a0 - q * a1) / det;
            a[m + j] = (p * a1 - q * a0) / det;
        }
    }
}

impl CascadeDims for Toy {
    fn n_x(&self) -> usize {
        2
    }
    fn n_y(&self) -> usize {
        self.m
    }
}

impl<S: Scalar> CascadeOf<S> for Toy {
    fn drift(&self, x: &[S], xd: &[S], out: &mut [S]) {
        out[0] = -(x[0].sin() * 0.5) - xd[0] * 0.2 + xd[0] * xd[1] * 0.1;
        out[1] = -(x[1].sin() * x[0].cos() * 0.3) - xd[1] * 0.1 + xd[0] * xd[0] * 0.05;
    }
    fn coupling(&self, x: &[S], _xd: &[S], out: &mut [S]) {
        self.h0(x, out);
        self.apply_p(x, out);
    }
    fn input_gain(&self, x: &[S], _xd: &[S], out: &mut [S]) {
        self.g0(x, out);
        self.apply_p(x, out);
    }
}

impl<S: Scalar> Assumption1Of<S> for Toy {
    fn factor(&self, x: &[S], _xd: &[S], p_inv: &mut [S], h0: &mut [S], g0: &mut [S]) {
        p_inv.copy_from_slice(&self.p_inv(x));
        self.h0(x, h0);
        self.g0(x, g0);
    }
}

impl Dims for Toy {
    fn n_states(&self) -> usize {
        2 * (2 + self.m)
    }
    fn n_inputs(&self) -> usize {
        self.m
    }
}

impl<S: Scalar> Dynamics<S> for Toy {
    fn xdot(&self, t: f64, x: &[S], u: &[S], out: &mut [S]) {
        Cascade(self.clone()).xdot(t, x, u, out);
    }
}

#[typetag::serde(name = "test-seed002-toy")]
impl Plant for Toy {
    fn state_names(&self) -> Vec<String> {
        (0..self.n_states()).map(|i| format!("w{i}")).collect()
    }
    fn input_names(&self) -> Vec<String> {
        (0..self.m).map(|i| format!("u{i}")).collect()
    }
}

// ---------------------------------------------------------------------------
// helpers

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()
}

/// $M_1$, $M_1^{-1}$ (2x2), and the bias $N$ of a 2-link flexible-joint robot.
fn m1_and_bias<L: MechanicsOf<f64>>(p: &L, x: &[f64]) -> ([f64; 4], [f64; 4], Vec<f64>) {
    let mut m = [0.0; 16];
    p.mass_matrix(&x[..4], &mut m);
    let m1 = [m[0], m[1], m[4], m[5]];
    let det = m1[0] * m1[3] - m1[1] * m1[2];
    let inv = [m1[3] / det, -m1[1] / det, -m1[2] / det, m1[0] / det];
    let mut b = vec![0.0; 4];
    p.bias(&x[..4], &x[4..8], &mut b);
    (m1, inv, b)
}

/// The closed-loop plant input at `state` for a fixed chain input `v`: $u$ of (19), then the plant's own map.
fn closed_loop_xdot<P: Seed002Plant>(plant: &dyn Plant, c: &TriangularBackstepping<P>, s: &[f64], v: f64) -> Vec<f64> {
    let u = c.triangulation(s, v).u;
    let mut tau = vec![0.0; plant.n_inputs()];
    assert!(c.plant().plant_input(s, &u, &mut tau));
    let mut out = vec![0.0; s.len()];
    plant.xdot(0.0, s, &tau, &mut out);
    out
}

/// The state after time `h` (negative: backwards) of the true plant under (19) with `v` fixed: RK4, 20 steps.
fn flow<P: Seed002Plant>(plant: &dyn Plant, c: &TriangularBackstepping<P>, s: &[f64], v: f64, h: f64) -> Vec<f64> {
    let steps = 20;
    let dt = h / steps as f64;
    let mut x = s.to_vec();
    let add = |x: &[f64], k: &[f64], a: f64| -> Vec<f64> { x.iter().zip(k).map(|(x, k)| x + a * k).collect() };
    for _ in 0..steps {
        let k1 = closed_loop_xdot(plant, c, &x, v);
        let k2 = closed_loop_xdot(plant, c, &add(&x, &k1, dt / 2.0), v);
        let k3 = closed_loop_xdot(plant, c, &add(&x, &k2, dt / 2.0), v);
        let k4 = closed_loop_xdot(plant, c, &add(&x, &k3, dt), v);
        for i in 0..x.len() {
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    x
}

struct Run {
    t: Vec<f64>,
    x: Vec<Vec<f64>>,
    u: Vec<Vec<f64>>,
    summary: nrfl_sim::RunSummary,
}

fn run(plant: &dyn Plant, c: &dyn Controller, x0: &[f64], t_end: f64, rtol: f64) -> Run {
    // the equilibrium may not be the origin: no norm-based stop, the tests check the end state
    let cfg = SimConfig { t_end, rtol, atol: rtol * 1e-2, converge_tol: Some(0.0), output_dt: Some(0.01), ..Default::default() };
    let p = SimProblem { plant, controller: c, x0, t0: 0.0 };
    let (mut t, mut x, mut u) = (Vec::new(), Vec::new(), Vec::new());
    let summary = simulate(&p, &cfg, &mut |r| {
        t.push(r.t);
        x.push(r.x.to_vec());
        u.push(r.u.to_vec());
    })
    .unwrap();
    Run { t, x, u, summary }
}

/// Runs from `x0`, checks convergence to the controller's equilibrium and a
/// non-increasing V at every sample; returns (time to stay within 1e-3, peak |tau_i|).
fn converges_with_monotone_v<P: Seed002Plant>(
    plant: &dyn Plant,
    c: &TriangularBackstepping<P>,
    x0: &[f64],
    t_end: f64,
    rtol: f64,
    envelope_tol: Option<f64>,
) -> (f64, Vec<f64>) {
    let r = run(plant, c, x0, t_end, rtol);
    assert_eq!(r.summary.outcome, Outcome::Horizon, "{:?} from {x0:?}", r.summary.outcome);
    let xe = c.equilibrium_state();
    let err = dist(&r.summary.final_state, xe);
    let v: Vec<f64> = r.x.iter().map(|x| c.lyapunov(x)).collect();
    let v0 = v[0];
    let cmin = c.gains().iter().cloned().fold(f64::INFINITY, f64::min);
    for k in 1..v.len() {
        // V drops by e^(-2 c_min 0.01) <= 0.98 between samples; what can raise it is the
        // integrator's state error (~rtol) mapped through x -> z, whose coefficients reach
        // ~(2c)^(2N-1) times the chain scales (1e9..1e10 here). 1e-12 V0 absolute covers it
        // (final state errors are ~1e-12, see the final-error check) and stays far below V
        // until V has fallen by 12 orders.
        assert!(v[k] <= v[k - 1] + 1e-12 * v0, "V rose at t = {}: {} -> {} (from {x0:?})", r.t[k], v[k - 1], v[k]);
        // V' = -sum c z^2 <= -2 c_min V: the exponential envelope (with uniform gains an
        // equality, so all of the integration error shows; only where the map x -> z is
        // well enough conditioned for it, see the callers)
        if let Some(tol) = envelope_tol {
            let bound = v0 * (-2.0 * cmin * r.t[k]).exp();
            assert!(v[k] <= bound * (1.0 + tol) + 1e-12 * v0, "V({}) = {} above the bound {bound}", r.t[k], v[k]);
        }
    }
    let t_conv = r.t.iter().zip(&r.x).rev().take_while(|(_, x)| dist(x, xe) < 1e-3).last().map(|(t, _)| *t).unwrap_or(f64::NAN);
    // V(0) decays at least like exp(-2 c_min t); by t_end the error is at the integrator's level
    assert!(err < 1e-6, "final error {err:e} from {x0:?}");
    let peaks = (0..r.u[0].len()).map(|k| r.u.iter().map(|u| u[k].abs()).fold(0.0, f64::max)).collect();
    (t_conv, peaks)
}

// ---------------------------------------------------------------------------
// (a) the generic construction on the section 4 robot against (28)-(33)

/// On FlexJoint2 at 200 random states: the generic feedback, chain, torque and
/// backstepping law equal the 2-link closed forms (29), (31)/(33) corrected, the
/// explicit tau of (32), and `FlexJoint2Backstepping`.
#[test]
fn generic_construction_equals_the_2_link_closed_forms() {
    let plant = FlexJoint2::default();
    let gains = vec![1.0, 2.0, 3.0, 2.0, 1.5, 2.5, 2.0, 1.0];
    let generic = TriangularBackstepping::new(plant.clone(), gains.clone(), true).unwrap();
    let special = FlexJoint2Backstepping::new(&plant, gains.clone().try_into().unwrap()).unwrap();
    let (e1, e2) = fj2::eta(&plant);
    assert_eq!(generic.scales(), &[1.0, 1.0, e1, e1 * e2][..]);
    let mut rng = Rng::new(20021);
    let (mut worst_tau, mut worst_chain, mut worst_law) = (0.0f64, 0.0f64, 0.0f64);
    for _ in 0..200 {
        let x = rng.vec(&[3.0, 3.0, 3.0, 3.0, 5.0, 5.0, 5.0, 5.0]);
        let v = 100.0 * rng.uniform();
        let t = generic.triangulation(&x, v);
        let xi = fj2::chain_state(&x);
        assert_eq!(generic.chain_state(&x), xi.to_vec());
        let (r1, r2) = fj2::rho(&plant, &xi);
        // O(1..1e3) quantities from a few dozen roundings (the generic route goes through
        // M1^-1 in f and back through P^-1 = M1): 1e-12 relative is ample
        let s = 1.0 + r1.abs().max(r2.abs()).max(t.u[1].abs());
        let chain_err = [
            (t.u[0] - v).abs(),                       // (30)
            (t.u[1] - fj2::alpha2(&plant, &x)).abs(), // (29)
            (t.l - e1).abs(),                         // (31) eta1 corrected
            (t.kappa - r1).abs(),                     // (31)/(33) rho1
            (t.e[0] - e2).abs(),                      // (31) eta2
            (t.c[0] - r2).abs(),                      // (31)/(33) rho2
            (t.coupling[0] - 1.0).abs(),              // (28)
            t.offset[0].abs(),
        ];
        let ce = chain_err.iter().cloned().fold(0.0, f64::max) / s;
        assert!(ce < 1e-12, "{chain_err:?} at {x:?}");
        worst_chain = worst_chain.max(ce);
        // (32) corrected: explicit torque vs the generic torque through (24)/(2)
        let mut tau = [0.0; 2];
        assert!(generic.plant().plant_input(&x, &t.u, &mut tau));
        let te = fj2::torque(&plant, &x, v);
        let st = 1.0 + te[0].abs().max(te[1].abs());
        // torques up to ~1e4 from a 4x4 solve with condition ~10: 1e-10 relative is many roundings
        let e = (tau[0] - te[0]).abs().max((tau[1] - te[1]).abs()) / st;
        assert!(e < 1e-10, "{tau:?} vs {te:?}");
        worst_tau = worst_tau.max(e);
    }
    // the backstepping law: the same recursion on the same chain, in a different
    // operation order; z reaches ~1e6 and v ~1e9 at these states, so compare relative
    // to the largest z and to |v| (the Taylor coefficients of order 7 amplify rounding)
    let mut rng = Rng::new(20022);
    for _ in 0..100 {
        let x = rng.vec(&[1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0]);
        let (zg, vg) = generic.z_and_v(&x);
        let (zs, vs) = special.z_and_v(&x);
        let zmax = zs.iter().fold(1.0f64, |a, z| a.max(z.abs()));
        let ez = zg.iter().zip(&zs).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) / zmax;
        let ev = (vg - vs).abs() / (1.0 + vs.abs());
        assert!(ez < 1e-10 && ev < 1e-10, "z {zg:?} vs {zs:?}, v {vg} vs {vs}");
        worst_law = worst_law.max(ez.max(ev));
        let mut a = [0.0; 2];
        let mut b = [0.0; 2];
        generic.control(0.0, &x, &Mode::default(), &mut a);
        special.control(0.0, &x, &Mode::default(), &mut b);
        let sc = 1.0 + b[0].abs().max(b[1].abs());
        assert!((a[0] - b[0]).abs() < 1e-9 * sc && (a[1] - b[1]).abs() < 1e-9 * sc, "{a:?} vs {b:?}");
    }
    println!("worst relative: chain (29)-(31)/(33) {worst_chain:.1e}, torque (32) {worst_tau:.1e}, z and v {worst_law:.1e}");
    assert_eq!(generic.equilibrium_state(), &special.equilibrium()[..]);
}

/// The printed general formulas (29), (31) and (32) of section 4, with
/// $M_1^{-1} = [[d_1, d_2], [d_2, d_3]]$ and $J$ of (27), on a 2-link planar arm
/// where $M_1$ is full ($d_2 \ne 0$, which the section 4 robot cannot show),
/// against the generic construction. $\eta_1$ with the factor $k_2$ (E002-C1) and
/// $M_3[1; 0]v$ (E002-C2); everything else as printed.
#[test]
fn printed_29_31_32_against_the_generic_construction_with_full_m1() {
    let plant = arm(2, 9.81);
    let c = TriangularBackstepping::new(plant.clone(), vec![DEFAULT_GAIN; 8], true).unwrap();
    let (k1, k2) = (plant.stiffness[0], plant.stiffness[1]);
    let m12 = plant.m2[0][1];
    let mut rng = Rng::new(20023);
    let mut min_d2 = f64::INFINITY;
    for _ in 0..200 {
        let x = rng.vec(&[3.0, 3.0, 3.0, 3.0, 4.0, 4.0, 4.0, 4.0]);
        let v = 50.0 * rng.uniform();
        let (q12, q21, q22) = (x[1], x[2], x[3]);
        let (m1, d, nb) = m1_and_bias(&plant, &x);
        let (d1, d2, d3) = (d[0], d[1], d[3]);
        min_d2 = min_d2.min(d2.abs());
        // J of (27) = -M1^-1 (C1 q1' + Ke q1 + G1 + F1) = -M1^-1 (N1 + Ke q2)
        let n1 = [nb[0] + k1 * q21, nb[1] + k2 * q22];
        let jj = [-(d1 * n1[0] + d2 * n1[1]), -(d2 * n1[0] + d3 * n1[1])];
        let alpha2 = (jj[0] - q12 + d1 * k1 * q21 + d2 * k2 * q22) / (d1 * m12); // (29)
        let rho1 = jj[1] + d2 / d1 * (q12 - jj[0]);
        let eta1 = k2 * (d3 - d2 * d2 / d1);
        let rho2 = (jj[0] - q12 + d2 * k2 * q22) / (d1 * m12);
        let eta2 = d1 * k1 / (d1 * m12);
        let t = c.triangulation(&x, v);
        let s = 1.0 + alpha2.abs().max(rho1.abs()).max(rho2.abs());
        // a 2x2 inverse and a few products on O(1e3) numbers: 1e-11 relative
        for (g, w, what) in
            [(t.u[1], alpha2, "(29)"), (t.kappa, rho1, "rho1"), (t.l, eta1, "eta1"), (t.c[0], rho2, "rho2"), (t.e[0], eta2, "eta2")]
        {
            assert!(close(g, w, 1e-11 * s), "{what}: generic {g} vs printed {w} at {x:?}");
        }
        // (32) with M3 [1; 0] v: tau = N2 - M2^T M1^-1 N1 + Mbar [0; alpha2] + M3 [1; 0] v
        let m2 = [[0.0, m12], [0.0, 0.0]];
        let m3 = &plant.m3;
        let minv_n1 = [d1 * nb[0] + d2 * nb[1], d2 * nb[0] + d3 * nb[1]];
        let minv_m2: Vec<[f64; 2]> =
            (0..2).map(|i| [d[2 * i] * m2[0][0] + d[2 * i + 1] * m2[1][0], d[2 * i] * m2[0][1] + d[2 * i + 1] * m2[1][1]]).collect();
        let mut tau_p = [0.0; 2];
        for r in 0..2 {
            let m2t_minv_n1 = m2[0][r] * minv_n1[0] + m2[1][r] * minv_n1[1];
            let mbar_r1 = m3[r][1] - (m2[0][r] * minv_m2[0][1] + m2[1][r] * minv_m2[1][1]);
            tau_p[r] = nb[2 + r] - m2t_minv_n1 + mbar_r1 * alpha2 + m3[r][0] * v;
        }
        let mut tau = [0.0; 2];
        assert!(c.plant().plant_input(&x, &t.u, &mut tau));
        let st = 1.0 + tau.iter().fold(0.0f64, |a, t| a.max(t.abs()));
        assert!(close(tau[0], tau_p[0], 1e-10 * st) && close(tau[1], tau_p[1], 1e-10 * st), "(32): {tau:?} vs {tau_p:?}");
        let _ = m1;
    }
    // the check is only informative if the off-diagonal d2 is really there
    assert!(min_d2 > 1e-4, "{min_d2}");
}

// ---------------------------------------------------------------------------
// (b) the chain (20) along the true dynamics

/// Along the true plant dynamics under (19) the chain coordinates obey (20):
/// (i) the forward dynamics' accelerations equal (20)'s right-hand side, and
/// (ii) a central difference of the chain state along the integrated flow equals it.
/// Plants: the section 4 robot, a 3-link planar arm (n = m = 3), and the toy
/// cascade with m = 4 > n = 2 (so (10) acts and the couplings vary with the state).
#[test]
fn chain_20_holds_along_the_true_dynamics() {
    fn check<P: Seed002Plant>(what: &str, plant: &dyn Plant, c: &TriangularBackstepping<P>, scale: &[f64], vmax: f64, seed: u64) {
        let mut rng = Rng::new(seed);
        let (mut worst_acc, mut worst_fd) = (0.0f64, 0.0f64);
        for _ in 0..40 {
            let s = rng.vec(scale);
            let v = vmax * rng.uniform();
            let rhs = c.chain_rhs(&s, v);
            let sd = closed_loop_xdot(plant, c, &s, v);
            let (n, m) = c.dims();
            let mut wd = vec![0.0; 2 * (n + m)];
            c.plant().to_cascade(&sd, &mut wd);
            let xid = chain_from_cascade(&wd, n, m);
            let big = 1.0 + rhs.iter().fold(0.0f64, |a, r| a.max(r.abs()));
            // (i): an M^-1 solve vs the triangulation: 1e-10 relative to the largest entry
            let ea = xid.iter().zip(&rhs).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) / big;
            assert!(ea < 1e-10, "{what}: xi' {xid:?} vs (20) {rhs:?} at {s:?}");
            worst_acc = worst_acc.max(ea);
            // (ii): h = 2e-5, central difference: truncation h^2/6 |xi'''| with |xi'''| up to
            // ~1e4 |xi'| here (the springs ring at ~50..500 rad/s), i.e. <~1e-6 relative;
            // rounding ~1e-16 |xi| / h ~ 1e-11; RK4 with 20 substeps is exact to far below that
            let h = 2e-5;
            let xp = c.chain_state(&flow(plant, c, &s, v, h));
            let xm = c.chain_state(&flow(plant, c, &s, v, -h));
            let fd: Vec<f64> = xp.iter().zip(&xm).map(|(a, b)| (a - b) / (2.0 * h)).collect();
            let ef = fd.iter().zip(&rhs).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) / big;
            assert!(ef < 1e-6, "{what}: central difference {fd:?} vs (20) {rhs:?}");
            worst_fd = worst_fd.max(ef);
        }
        println!("{what}: worst relative mismatch with (20): accelerations {worst_acc:.1e}, central differences {worst_fd:.1e}");
    }
    let p2 = FlexJoint2::default();
    let c2 = TriangularBackstepping::new(p2.clone(), vec![DEFAULT_GAIN; 8], true).unwrap();
    check("flexjoint2", &p2, &c2, &[2.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0, 3.0], 50.0, 20024);
    let p3 = arm(3, 9.81);
    let c3 = TriangularBackstepping::new(p3.clone(), vec![DEFAULT_GAIN; 12], true).unwrap();
    check("3-link arm", &p3, &c3, &[1.5; 12], 50.0, 20025);
    let toy = Toy::good(4);
    let ct = TriangularBackstepping::new(Cascade(toy.clone()), vec![DEFAULT_GAIN; 12], true).unwrap();
    check("toy n = 2, m = 4", &toy, &ct, &[1.0; 12], 10.0, 20026);
}

/// The structure of (20) for m = 4 > n = 2: levels y3, y4, x1, x2, y2, y1 with
/// unit couplings on the (10)-rows and (14)-rows, l and e2 of (15), (17) below,
/// and (10) as corrected: u_3 = y_4, u_4 = x_1 (E002-T2).
#[test]
fn chain_20_structure_for_m_greater_than_n() {
    let toy = Toy::good(4);
    let mut rng = Rng::new(20027);
    for _ in 0..20 {
        let w = rng.vec(&[1.0; 12]);
        let t = triangulate(&toy, &ZeroDesign, &w, 0.3);
        let (x1, y4) = (w[0], w[7]);
        assert_eq!(t.u[2], y4, "u_3 = alpha_3 = y_4");
        assert_eq!(t.u[3], x1, "u_4 = alpha_4 = x_1");
        assert_eq!(t.coupling[..3], [1.0, 1.0, 1.0]);
        assert_eq!(t.offset[..3], [0.0, 0.0, 0.0]);
        assert_eq!((t.coupling[3], t.coupling[4]), (t.l, t.e[0]));
        // l = h22 / d22 = (2 + 0.5 cos x2) / 1.5, e2 = -h11 / g12 = 1 / (1 + 0.2 cos x1)
        assert!(close(t.l, (2.0 + 0.5 * w[1].cos()) / 1.5, 1e-15));
        assert!(close(t.e[0], 1.0 / (1.0 + 0.2 * w[0].cos()), 1e-15));
        assert_eq!(t.offset[5], 0.3);
    }
}

/// (16) as printed ends the last row's sum of $g_{n-1,j}\alpha_j$ at $j = n$ (an empty
/// sum): a $u_n$ solved from that row drops $g_{n-1,j}\alpha_j$, $j > n$, and the plant's
/// $\ddot x_{n-1}$ misses $x_n$ by $P$ times that. (17)'s $c_n$, summing to $m$, is right.
#[test]
fn printed_16_upper_limit_drops_the_extra_inputs() {
    let toy = Toy::good(4);
    let mut rng = Rng::new(20028);
    let mut smallest = f64::INFINITY;
    for _ in 0..50 {
        let mut w = rng.vec(&[1.0; 12]);
        // x1 = alpha_4 and y4 = alpha_3 away from 0 with one sign, so the dropped
        // g13 alpha_3 + g14 alpha_4 = 0.4 y4 + 0.2 cos(x2) x1 cannot cancel (|x2| < 1)
        w[0] = w[0].signum() * (0.3 + w[0].abs());
        w[7] = w[0].signum() * (0.3 + w[7].abs());
        let t = triangulate(&toy, &ZeroDesign, &w, 0.0);
        let (x, xd, y) = (&w[0..2], &w[2..4], &w[4..8]);
        let acc = |u: &[f64]| {
            let mut out = [0.0; 2];
            nrfl_models::cascade::cascade_acceleration(&toy, x, xd, y, u, &mut out);
            out
        };
        // (17) as printed (sum to m): the chain row x1'' = x2 holds
        let a = acc(&t.u);
        assert!(close(a[0], x[1], 1e-12), "{} vs {}", a[0], x[1]);
        // (16) as printed: the row-1 equation without g_{1,3} alpha_3 + g_{1,4} alpha_4
        let mut g0 = [0.0; 8];
        let mut h0 = [0.0; 8];
        let mut d = [0.0; 4];
        toy.factor(x, xd, &mut d, &mut h0, &mut g0);
        let mut u = t.u.clone();
        u[1] += (g0[2] * t.u[2] + g0[3] * t.u[3]) / g0[1];
        let b = acc(&u);
        smallest = smallest.min((b[0] - x[1]).abs());
    }
    println!("printed (16) limit: smallest |x1'' - x2| = {smallest:.3}");
    // >= P11 (0.4 * 0.3 + 0.2 cos(1) * 0.3) with P11 = 1.5 / det(P^-1) >= 0.25
    assert!(smallest > 0.02, "{smallest}");
}

// ---------------------------------------------------------------------------
// (c) closed loop: convergence and a monotone V

/// The section 4 robot from its printed start and four random starts; default gains.
#[test]
fn flexjoint2_converges_with_monotone_lyapunov_function() {
    let plant = FlexJoint2::default();
    let c = TriangularBackstepping::new(plant.clone(), vec![DEFAULT_GAIN; 8], true).unwrap();
    let mut starts = vec![vec![0.0, PI / 4.0, 0.0, PI / 8.0, 0.0, 0.0, 0.0, 0.0]];
    let mut rng = Rng::new(20029);
    for _ in 0..4 {
        let mut s = rng.vec(&[PI / 4.0, PI / 4.0, PI / 4.0, PI / 4.0, 0.5, 0.5, 0.5, 0.5]);
        s[3] += plant.p7 / plant.k2;
        starts.push(s);
    }
    // at rest with joint 1's spring unloaded (q21 = q11), like the printed start
    for _ in 0..3 {
        let d = rng.vec(&[PI / 4.0, PI / 4.0, PI / 8.0]);
        starts.push(vec![d[0], d[1], d[0], d[1] + d[2], 0.0, 0.0, 0.0, 0.0]);
    }
    for (i, s) in starts.iter().enumerate() {
        let (t_conv, peaks) = converges_with_monotone_v(&plant, &c, s, 15.0, 1e-10, Some(1e-6));
        println!("flexjoint2 start {i}: within 1e-3 of q_e from t = {t_conv:.2} s, peak |tau| = {peaks:.1?}");
        assert!(t_conv < 10.0, "{t_conv}");
        if i == 0 {
            // the printed start, same law as `backstepping`: 12.7 and 119.8 N m (seed002_backstepping.rs)
            assert!(peaks[0] < 50.0 && peaks[1] < 150.0, "{peaks:?}");
        }
    }
}

/// The 3-link vertical planar arm (n = m = 3, couplings from M1 = P^-1 full) and the
/// toy cascade (n = 2, m = 4, state-dependent couplings) from random starts.
/// The starts are small (arm: 0.01 around the rest point, default c = 8; toy: 0.02, c = 2):
/// with 12 first-order steps and uniform gains the design's transient amplification is large
/// (arm with c = 4: x up to ~2.5e4 times the initial offset, see `unit_coupling_gains_reach_the_equilibrium_with_bounded_excursions`; the
/// toy peaks at |u1| ~ 1e4 even so, and leaves the domain from 0.1 with c = 8), so larger
/// offsets give absurd transients, though V still decreases. Not tuned further.
#[test]
fn n_link_arm_and_toy_cascade_converge_with_monotone_lyapunov_function() {
    let plant = arm(3, 9.81);
    let c = TriangularBackstepping::new(plant.clone(), vec![default_gain(12); 12], true).unwrap();
    let xe = c.equilibrium_state().to_vec();
    let mut rng = Rng::new(20030);
    for i in 0..2 {
        let s: Vec<f64> = xe.iter().zip(rng.vec(&[0.01; 12])).map(|(e, d)| e + d).collect();
        // no envelope check: x -> z amplifies the integrator's error by ~1e10 here, and with
        // uniform gains V = V0 e^(-2ct) exactly, so the numerical V drifts above it (0.4 % at t = 1.7 s)
        let (t_conv, peaks) = converges_with_monotone_v(&plant, &c, &s, 15.0, 1e-9, None);
        println!("3-link arm start {i}: within 1e-3 from t = {t_conv:.2} s, peak |tau| = {peaks:.1?}");
    }
    let toy = Toy::good(4);
    let ct = TriangularBackstepping::new(Cascade(toy.clone()), vec![2.0; 12], true).unwrap();
    assert_eq!(ct.equilibrium_state(), &[0.0; 12][..]);
    for i in 0..2 {
        let s = rng.vec(&[0.02; 12]);
        let (t_conv, peaks) = converges_with_monotone_v(&toy, &ct, &s, 15.0, 1e-9, Some(1e-6));
        println!("toy start {i}: within 1e-3 from t = {t_conv:.2} s, peak |u| = {peaks:.1?}");
    }
}

/// $\dot V = -\sum c_j z_j^2$ at random states of the toy cascade (state-dependent
/// couplings, the case the section 4 robot cannot test): central difference of V
/// along the true closed loop.
#[test]
fn lyapunov_derivative_matches_the_design_with_varying_couplings() {
    let toy = Toy::good(3);
    let c = TriangularBackstepping::new(Cascade(toy.clone()), vec![1.0, 2.0, 3.0, 2.0, 1.5, 2.5, 2.0, 1.0, 3.0, 2.0], true).unwrap();
    let mut rng = Rng::new(20031);
    for _ in 0..20 {
        let s = rng.vec(&[0.5; 10]);
        let f = |x: &[f64]| {
            let mut u = vec![0.0; 3];
            c.control(0.0, x, &Mode::default(), &mut u);
            let mut out = vec![0.0; 10];
            toy.xdot(0.0, x, &u, &mut out);
            out
        };
        let fd = nrfl_tests::rate_along(|x: &[f64]| f(x).to_vec(), |x: &[f64]| c.lyapunov(x), &s, 1e-5);
        let want = c.lyapunov_rate(&s);
        // straight-line steps follow the flow to O(h^2); V up to ~1e3 here, rounding ~1e-16 * 1e3 / 1e-5
        assert!((fd - want).abs() < 1e-5 * want.abs() + 1e-6, "{fd} vs {want}");
    }
}

// ---------------------------------------------------------------------------
// (d) bad input: errors, not panics

fn err_of<T>(r: Result<T, Error>) -> String {
    match r {
        Err(e) => e.to_string(),
        Ok(_) => panic!("expected an error"),
    }
}

#[test]
fn plants_outside_the_class_are_refused_with_a_clear_error() {
    let spec = |s: &str| -> Box<dyn ControllerSpec> { serde_json::from_str(s).unwrap() };
    let dflt = spec(r#"{"type": "triangular-backstepping"}"#);
    // the link-rotor coupling m12 = 0: g_{1,2} = 0, (17) would divide by it
    let m = err_of(dflt.build(&FlexJoint2 { p4: 0.0, ..Default::default() }));
    assert!(m.contains("g_{1,2}") && m.contains("m_{1,2}"), "{m}");
    let mut p3 = arm(3, 9.81);
    p3.m2[1][2] = 0.0;
    let m = err_of(dflt.build(&p3));
    assert!(m.contains("g_{2,3}"), "{m}");
    // m < n
    let m = err_of(check_assumption_1(&Toy::good(1)));
    assert!(m.contains("m >= n"), "{m}");
    assert!(TriangularBackstepping::new(Cascade(Toy::good(1)), vec![1.0; 6], true).is_err());
    // H0 not upper triangular, g12 = 0
    let m = err_of(TriangularBackstepping::new(Cascade(Toy { h21: 0.7, ..Toy::good(3) }), vec![1.0; 10], true));
    assert!(m.contains("upper triangular") && m.contains("H0[1][0]"), "{m}");
    let m = err_of(TriangularBackstepping::new(Cascade(Toy { g12: 0.0, ..Toy::good(3) }), vec![1.0; 10], true));
    assert!(m.contains("g_{1,2}"), "{m}");
    // not the backstepping paper's plant at all
    let m = err_of(dflt.build(&PprRobot::default()));
    assert!(m.contains("cascade form"), "{m}");
    // too long a chain for the Taylor order (n = 5: 20 steps)
    let m = err_of(dflt.build(&arm(5, 0.0)));
    assert!(m.contains("Jet"), "{m}");
    // gains
    for b in [
        r#"{"type": "triangular-backstepping", "gains": [1, 2, 3]}"#,
        r#"{"type": "triangular-backstepping", "c": -1}"#,
        r#"{"type": "triangular-backstepping", "c": 1, "gains": [1, 1, 1, 1, 1, 1, 1, 1]}"#,
        r#"{"type": "triangular-backstepping", "gains": [1, 1, 1, 0, 1, 1, 1, 1]}"#,
    ] {
        assert!(spec(b).build(&FlexJoint2::default()).is_err(), "{b}");
    }
    assert!(serde_json::from_str::<Box<dyn ControllerSpec>>(r#"{"type": "triangular-backstepping", "k": 1}"#).is_err());
    // and the good ones build, with 2(n + m) steps
    let c = dflt.build(&FlexJoint2::default()).unwrap();
    assert_eq!((c.n_states(), c.n_inputs(), c.coordinates().map_or(0, |k| k.names().len())), (8, 2, 9));
    let c = spec(r#"{"type": "triangular-backstepping", "c": 3, "scaled": false}"#).build(&arm(3, 9.81)).unwrap();
    assert_eq!((c.n_states(), c.n_inputs(), c.coordinates().map_or(0, |k| k.names().len())), (12, 3, 13));
}

/// Uniform unit-coupling gains: on the section 4 robot every gain of the
/// table reaches q_e with torques below 200 N m; on the 3-link arm from a
/// 0.01 rad offset c = 8 keeps the excursion an order of magnitude below
/// c = 4's (why c = 8 was the unit-coupling default for 12-step chains).
#[test]
fn unit_coupling_gains_reach_the_equilibrium_with_bounded_excursions() {
    let p2 = FlexJoint2::default();
    let x0 = [0.0, PI / 4.0, 0.0, PI / 8.0, 0.0, 0.0, 0.0, 0.0];
    for g in [3.0, 4.0, 6.0] {
        let c = TriangularBackstepping::new(p2.clone(), vec![g; 8], true).unwrap();
        let r = run(&p2, &c, &x0, 15.0, 1e-10);
        let peak = (0..2).map(|k| r.u.iter().map(|u| u[k].abs()).fold(0.0, f64::max)).fold(0.0, f64::max);
        let err = dist(&r.summary.final_state, c.equilibrium_state());
        // 15 s at rate >= 3: at the integration tolerance
        assert!(err < 1e-9, "flexjoint2 c = {g}: final error {err:e}");
        assert!(peak < 200.0, "flexjoint2 c = {g}: peak |tau| {peak}");
    }
    let p3 = arm(3, 9.81);
    let mut excursion = Vec::new();
    for g in [4.0, 8.0] {
        let c = TriangularBackstepping::new(p3.clone(), vec![g; 12], true).unwrap();
        let mut x0 = c.equilibrium_state().to_vec();
        x0[0] += 0.01;
        let r = run(&p3, &c, &x0, 15.0, 1e-9);
        let err = dist(&r.summary.final_state, c.equilibrium_state());
        assert!(err < 1e-8, "3-link c = {g}: final error {err:e}");
        excursion.push(r.x.iter().map(|x| dist(x, c.equilibrium_state())).fold(0.0, f64::max));
    }
    assert!(excursion[1] * 10.0 < excursion[0], "largest |x - x_e| for c = 4, 8: {excursion:?}");
}

// ---------------------------------------------------------------------------
// the compiled law

/// Checks the compiled chain input of `c` against the jet code at the
/// equilibrium and `rounds` random states `amp` around it: `==` (the tape
/// performs the jet code's `f64` operations on the same operands in the same
/// order; only signs of zeros may differ, which `==` identifies), and the
/// controller's torque is the one the jet code's $v$ gives, `==`.
fn compiled_equals_jets<P: Seed002Plant>(what: &str, c: &TriangularBackstepping<P>, amp: f64, rng: &mut Rng) -> usize {
    let law = c.compiled().unwrap_or_else(|| panic!("{what}: the step law is straight-line code, it traces"));
    let ns = c.n_states();
    assert_eq!((law.n_inputs(), law.n_outputs()), (ns, 1), "{what}");
    println!("{what}: {}", law.stats());
    let xe = c.equilibrium_state().to_vec();
    let mut states = Vec::new();
    for round in 0..30 {
        let s: Vec<f64> = if round == 0 { xe.clone() } else { xe.iter().zip(rng.vec(&vec![amp; ns])).map(|(a, d)| a + d).collect() };
        let jets = c.v_by_jets(&s);
        assert!(jets.is_finite(), "{what}, {s:?}: v = {jets}");
        let mut v = [f64::NAN];
        law.eval(&c.cascade_state(&s), &mut v);
        assert!(v[0] == jets, "{what}, state {s:?}: tape v = {:e}, jets v = {jets:e}", v[0]);
        let mut u = vec![f64::NAN; c.n_inputs()];
        Control::<f64>::control(c, 0.0, &s, &Mode::default(), &mut u);
        assert_eq!(u, c.inputs_for_v(&s, jets).1, "{what}, state {s:?}");
        states.push(c.cascade_state(&s));
    }
    // the tape on lanes (not offered to the sweep: the torque map from v is f64
    // code) gives each lane's f64 value, bit for bit
    for group in states.chunks_exact(LANES) {
        let w: Vec<Batch> = (0..ns).map(|i| Lanes(std::array::from_fn(|l| group[l][i]))).collect();
        let mut vl = [Batch::splat(f64::NAN)];
        law.eval_lanes(&w, &mut vl);
        for (l, wl) in group.iter().enumerate() {
            let mut v = [f64::NAN];
            law.eval(wl, &mut v);
            assert_eq!(vl[0].0[l].to_bits(), v[0].to_bits(), "{what}, lane {l}");
        }
    }
    // the whole step law as one tape (the flexible-joint robots' input map
    // traces, and their map to the cascade, so it is x -> tau: a straight-line
    // program the sweeps trace with the plant): the controller's f64 torque is
    // the parts' (chain input tape, then (19) and the input map on f64), `==`;
    // on lanes, bit for bit
    let whole = c.compiled_torque().unwrap_or_else(|| panic!("{what}: the input map traces, so the whole law does"));
    assert!(c.straight_line().is_some(), "{what}: the whole law is a program of the plant state");
    println!("{what}, whole law: {}", whole.stats());
    let plant_states: Vec<Vec<f64>> = states
        .iter()
        .map(|w| {
            let mut x = vec![0.0; ns];
            c.plant().from_cascade(w, &mut x);
            x
        })
        .collect();
    for x in &plant_states {
        let mut u = vec![f64::NAN; c.n_inputs()];
        Control::<f64>::control(c, 0.0, x, &Mode::default(), &mut u);
        assert_eq!(u, c.torque_by_parts(x), "{what}, state {x:?}");
    }
    nrfl_tests::assert_lanes_match_f64(what, c, &plant_states);
    law.stats().instructions
}

/// The traced chain input equals the jet law on the shipped scenarios'
/// plants and designs: `flexjoint2-triangular` (c = 4, scaled and not, and
/// the bandwidth design), the 3-link arm of `flexjoint3-triangular` (its
/// bandwidth design, and uniform c = 8 unscaled), the concrete plant and the
/// same plant behind `dyn Plant` (as the specs build it).
#[test]
fn compiled_chain_input_is_the_jet_law() {
    let mut rng = Rng::new(90021);
    let fj2 = FlexJoint2::default();
    for scaled in [true, false] {
        let c = TriangularBackstepping::new(fj2.clone(), vec![DEFAULT_GAIN; 8], scaled).unwrap();
        compiled_equals_jets(&format!("flexjoint2 c = 4, scaled = {scaled}"), &c, 0.5, &mut rng);
        let dynamic = TriangularBackstepping::new(PlantCascade::new(&fj2, "t").unwrap(), vec![DEFAULT_GAIN; 8], scaled).unwrap();
        compiled_equals_jets(&format!("dyn flexjoint2 c = 4, scaled = {scaled}"), &dynamic, 0.5, &mut rng);
    }
    let bw = TriangularBackstepping::new(fj2.clone(), vec![1.0; 8], true).unwrap().with_bandwidth(None, 2.0).unwrap();
    compiled_equals_jets("flexjoint2 bandwidth", &bw, 0.5, &mut rng);

    let fj3 = nrfl_tests::flexjoint3_scenario_plant(9.81);
    let pc = PlantCascade::new(&*fj3, "t").unwrap();
    let bw3 = TriangularBackstepping::new(pc.clone(), vec![1.0; 12], true).unwrap().with_bandwidth(None, 2.0).unwrap();
    compiled_equals_jets("flexjoint3 bandwidth", &bw3, 0.05, &mut rng);
    let unit3 = TriangularBackstepping::new(pc, vec![8.0; 12], false).unwrap();
    compiled_equals_jets("flexjoint3 c = 8, scaled = false", &unit3, 0.05, &mut rng);
}
