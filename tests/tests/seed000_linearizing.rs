//! The linearization paper, section 3: the global nonregular linearizing controller (20)-(27)
//! (corrected) for the n-link flexible-joint robot (19) under Assumption 4.

use nrfl_controllers::linearizing::flexjoint::FlexJointLinearizing;
use nrfl_core::Scalar;
use nrfl_core::hurwitz::gains_from_poles;
use nrfl_core::linalg::solve_in_place;
use nrfl_core::mechanics::{MechanicsOf, partial_feedback};
use nrfl_core::{Control, Controller, ControllerSpec, Dynamics, Error, Mode};
use nrfl_models::FlexJoint;
use nrfl_sim::{Outcome, SimConfig, SimProblem, simulate};
use nrfl_tests::ddjet::{ChainSolution, Dd, DdJet, dd_factorial, dd_flow_jets};
use nrfl_tests::{Rng, brunovsky_solution};

fn arm(n: usize, gravity: f64) -> FlexJoint {
    nrfl_tests::planar_arm(n, gravity)
}

fn m1_and_bias(p: &FlexJoint, x: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let n = p.n_links();
    let nq = 2 * n;
    let mut m = vec![0.0; nq * nq];
    MechanicsOf::<f64>::mass_matrix(p, &x[..nq], &mut m);
    let mut b = vec![0.0; nq];
    MechanicsOf::<f64>::bias(p, &x[..nq], &x[nq..], &mut b);
    let m1 = (0..n * n).map(|k| m[(k / n) * nq + k % n]).collect();
    (m1, b)
}

/// The printed formulas of (23) (with FINDINGS' corrections: $\eta_1 = a_n + \delta_n$,
/// $A^{-1}\theta$): $\delta = N$, $a_n$, $\rho$, $\theta$, then $[u_2..u_n] = A^{-1}\theta$.
fn formulas_23(p: &FlexJoint, x: &[f64]) -> (f64, Vec<f64>) {
    let n = p.n_links();
    let (m1, b) = m1_and_bias(p, x);
    let q1 = &x[..n];
    let q2 = &x[n..2 * n];
    // delta = N = -M1^{-1}(C1 qd1 + Ke q1 + G1 + F1); bias top = C1 qd1 + G1 + F1 + Ke(q1 - q2)
    let mut delta: Vec<f64> = (0..n).map(|i| -(b[i] + p.stiffness[i] * q2[i])).collect();
    let mut a = m1.clone();
    assert!(solve_in_place(&mut a, &mut delta));
    let d = |i: usize, j: usize| m1[i * n + j];
    let an = (p.stiffness[n - 1] * q2[n - 1] - (0..n - 1).map(|i| d(n - 1, i) * (q1[i + 1] - delta[i])).sum::<f64>()) / d(n - 1, n - 1);
    let eta1 = an + delta[n - 1];
    let rho: Vec<f64> = (0..n).map(|i| if i + 1 < n { q1[i + 1] - delta[i] } else { eta1 - delta[n - 1] }).collect();
    let theta: Vec<f64> = (0..n - 1).map(|i| p.stiffness[i] * q2[i] - (0..n).map(|j| d(i, j) * rho[j]).sum::<f64>()).collect();
    // A: rows 0..n-1, columns 1..n of M2 (upper triangular)
    let mut amat: Vec<f64> = (0..(n - 1) * (n - 1)).map(|k| p.m2[k / (n - 1)][k % (n - 1) + 1]).collect();
    let mut u = theta;
    assert!(solve_in_place(&mut amat, &mut u));
    (eta1, u)
}

fn random_state(r: &mut Rng, n: usize, scale: f64) -> Vec<f64> {
    r.vec(&vec![scale; 4 * n])
}

/// The controller's backward solution (9) equals the printed (23) (corrected),
/// and under its torque the plant (19) has $\ddot q_1 = [q_{1,2}, .., q_{1,n}, \eta_1]$
/// (8) and $\ddot q_2 = u$ (21), with the partial feedback equal to (20) written out.
#[test]
fn backward_solution_matches_23_and_the_plant() {
    for n in [2, 3, 4] {
        let p = arm(n, 9.81);
        let c = FlexJointLinearizing::all_poles_at(p.clone(), 1.0).unwrap();
        let mut r = Rng::new(40 + n as u64);
        for _ in 0..50 {
            let x = random_state(&mut r, n, 2.0);
            let (mut w, mut u) = (vec![0.0; n], vec![0.0; n]);
            c.backward(&x, &mut w, &mut u);
            u[0] = r.uniform() * 4.0 - 2.0;
            let (eta1, u_rest) = formulas_23(&p, &x);
            // two LU routes on O(1) matrices with entries <= ~10: 1e-10 relative
            assert!((w[n - 1] - eta1).abs() < 1e-10 * (1.0 + eta1.abs()), "n = {n}: eta1 {} vs {eta1}", w[n - 1]);
            for i in 0..n - 1 {
                assert!((u[i + 1] - u_rest[i]).abs() < 1e-10 * (1.0 + u_rest[i].abs()), "n = {n}: u{}", i + 2);
            }
            let pf = partial_feedback::<f64, FlexJoint>(&p, &x[..2 * n], &x[2 * n..]).unwrap();
            let mut tau = vec![0.0; n];
            pf.torque(&u, &mut tau);
            // (20) rearranged: tau = M2^T qdd1 + M3 u + Ke(q2 - q1) + F2 with qdd1 = w
            let (_, b) = m1_and_bias(&p, &x);
            for i in 0..n {
                let t20 = (0..n).map(|j| p.m2[j][i] * w[j] + p.m3[i][j] * u[j]).sum::<f64>() + b[n + i];
                assert!((tau[i] - t20).abs() < 1e-9 * (1.0 + t20.abs()), "n = {n}: tau{} {} vs {t20}", i + 1, tau[i]);
            }
            let mut xd = vec![0.0; 4 * n];
            Dynamics::<f64>::xdot(&p, 0.0, &x, &tau, &mut xd);
            for i in 0..n {
                // forward dynamics solves M (condition ~1e2-1e3): 1e-8 relative
                assert!((xd[2 * n + i] - w[i]).abs() < 1e-8 * (1.0 + w[i].abs()), "n = {n}: qdd1_{}", i + 1);
                assert!((xd[3 * n + i] - u[i]).abs() < 1e-8 * (1.0 + u[i].abs()), "n = {n}: qdd2_{}", i + 1);
            }
        }
    }
}

/// (22): the engine's $z$ starts with $[q_{1,1}, \dot q_{1,1}, \dots, q_{1,n}, \dot q_{1,n}, \eta_1]$;
/// the relative degree is $4n$: $\partial z_k/\partial\dot q_{2,1} = 0$ for $k < 4n$ and
/// $\gamma_1 = \partial\eta_{2n}/\partial\dot q_{2,1} = \partial z_{4n}/\partial\dot q_{2,1} \ne 0$ (23).
#[test]
fn relative_degree_is_4n_and_z_is_22() {
    for n in [2, 3, 4] {
        let p = arm(n, 9.81);
        let c = FlexJointLinearizing::all_poles_at(p.clone(), 1.0).unwrap();
        let mut r = Rng::new(50 + n as u64);
        for _ in 0..10 {
            let x = random_state(&mut r, n, 1.0);
            let l = c.linearization(&x);
            for i in 0..n {
                assert!((l.z[2 * i] - x[i]).abs() < 1e-12, "z{} = q1_{}", 2 * i + 1, i + 1);
                assert!((l.z[2 * i + 1] - x[2 * n + i]).abs() < 1e-12, "z{} = dq1_{}", 2 * i + 2, i + 1);
            }
            let (eta1, _) = formulas_23(&p, &x);
            assert!((l.z[2 * n] - eta1).abs() < 1e-10 * (1.0 + eta1.abs()));
            assert!(l.gamma1.is_finite() && l.gamma1.abs() > 1e-6, "n = {n}: gamma1 = {}", l.gamma1);
            // central differences in dq2_1 with step 1e-5: truncation O(h^2 |z'''|) plus
            // rounding O(eps |z| / h); relative 1e-6 of the derivative scale is well above both
            let hstep = 1e-5;
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[3 * n] += hstep;
            xm[3 * n] -= hstep;
            let (lp, lm) = (c.linearization(&xp), c.linearization(&xm));
            let scale = l.z.iter().map(|v| v.abs()).fold(1.0, f64::max);
            for k in 0..4 * n {
                let dz = (lp.z[k] - lm.z[k]) / (2.0 * hstep);
                let expected = if k == 4 * n - 1 { l.gamma1 } else { 0.0 };
                assert!((dz - expected).abs() < 1e-5 * scale.max(l.gamma1.abs()), "n = {n}: dz{}/d dq2_1 = {dz} vs {expected}", k + 1);
            }
        }
    }
}

/// One closed-loop run of the n-link arm from a random start near its rest point:
/// the summary and the worst deviation of $z(t)$ from the exact Brunovsky solution,
/// relative to $|z(0)|$.
fn brunovsky_run(n: usize, lambda: f64, gravity: f64, seed: u64) -> (nrfl_sim::RunSummary, f64) {
    let p = arm(n, gravity);
    let c = FlexJointLinearizing::all_poles_at(p.clone(), lambda).unwrap();
    let xe = c.equilibrium().unwrap_or(vec![0.0; 4 * n]);
    let mut r = Rng::new(seed);
    // links displaced by ~0.05 rad, motors within ~2e-3 rad of them (springs nearly
    // unloaded), small velocities: a start that does not excite the fast spring modes
    // far beyond the closed-loop bandwidth lambda
    let mut dx = random_state(&mut r, n, 0.01);
    for i in 0..n {
        dx[i] *= 5.0;
        dx[n + i] = dx[i] + 0.2 * dx[n + i];
    }
    let x0: Vec<f64> = xe.iter().zip(&dx).map(|(a, b)| a + b).collect();
    let mut z0 = vec![0.0; 4 * n];
    nrfl_core::Coordinates::transform(&c, &x0, &mut z0);
    let d0 = dx.iter().map(|v| v * v).sum::<f64>().sqrt();
    let cfg =
        SimConfig { t_end: 40.0, rtol: 1e-11, atol: 1e-13, converge_tol: Some(1e-6 * d0), output_dt: Some(0.25), ..Default::default() };
    let mut worst = 0.0f64;
    let mut z = vec![0.0; 4 * n];
    // relative to the initial |z| (the solution decays: relative to |z(t)| the
    // absolute integration error atol ~1e-13 would dominate as z -> 0)
    let norm = z0.iter().map(|v| v * v).sum::<f64>().sqrt();
    let s = simulate(&SimProblem { plant: &p, controller: &c, x0: &x0, t0: 0.0 }, &cfg, &mut |rec| {
        nrfl_core::Coordinates::transform(&c, rec.x, &mut z);
        let zl = brunovsky_solution(&z0, lambda, rec.t);
        let err = (0..4 * n).map(|i| (z[i] - zl[i]).powi(2)).sum::<f64>().sqrt();
        worst = worst.max(err / norm);
    })
    .unwrap();
    println!(
        "n = {n}, lambda = {lambda}, g = {gravity}: {:?} at t = {:.2}, final |x - xe| = {:.2e} (start {d0:.2e}), worst rel z error {worst:.2e}, max |tau| {:.3}, {} steps",
        s.outcome, s.t_final, s.final_norm, s.max_abs_input, s.n_steps
    );
    (s, worst)
}

/// From random states near the rest point (the origin, or $q_2 = K_e^{-1}G_1(0)$ under
/// gravity), the closed loop converges and $z(t)$ is the exact Brunovsky solution
/// (25)-(26) with all poles at $-\lambda$.
#[test]
fn closed_loop_is_brunovsky_and_converges() {
    for (n, lambda, gravity, seed) in [(2, 10.0, 9.81, 61), (2, 6.0, 0.0, 62), (3, 8.0, 0.0, 63), (3, 8.0, 9.81, 64)] {
        let (s, worst) = brunovsky_run(n, lambda, gravity, seed);
        assert_eq!(s.outcome, Outcome::Converged, "n = {n}: {s:?}");
        // rtol 1e-11 over a 4n-state run; z is read through 4n-1 jet passes (~1e-12 each): 1e-6 is loose
        assert!(worst < 1e-6, "n = {n}: worst relative z error {worst:e}");
    }
}

/// Assumption 4 ($m_{i,i+1} \ne 0$) failing is refused with `NotApplicable`;
/// the spec builds only for `flexjoint` plants and checks the poles' count.
#[test]
fn spec_refuses_assumption_4_violations_and_other_plants() {
    let spec: Box<dyn ControllerSpec> = serde_json::from_str(r#"{"type": "flexjoint-linearizing", "lambda": 2.0}"#).unwrap();
    assert!(spec.build(&arm(2, 9.81)).is_ok());
    assert!(spec.build(&arm(3, 0.0)).is_ok());
    for n in [2, 3] {
        let mut p = arm(n, 0.0);
        p.m2[n - 2][n - 1] = 0.0;
        match spec.build(&p) {
            Err(Error::NotApplicable(msg)) => assert!(msg.contains("Assumption 4"), "{msg}"),
            other => panic!("n = {n}: expected NotApplicable, got {other:?}"),
        }
    }
    assert!(matches!(spec.build(&nrfl_models::FlexJoint2::default()), Err(Error::NotApplicable(_))));
    let bad: Box<dyn ControllerSpec> = serde_json::from_str(r#"{"type": "flexjoint-linearizing", "poles": [[-1, 0]]}"#).unwrap();
    assert!(bad.build(&arm(2, 0.0)).is_err());
    // defaults (lambda = 1) and unknown keys refused
    let default: Box<dyn ControllerSpec> = serde_json::from_str(r#"{"type": "flexjoint-linearizing"}"#).unwrap();
    assert!(default.build(&arm(2, 0.0)).is_ok());
    assert!(serde_json::from_str::<Box<dyn ControllerSpec>>(r#"{"type": "flexjoint-linearizing", "gain": 1}"#).is_err());
    let neg: Box<dyn ControllerSpec> = serde_json::from_str(r#"{"type": "flexjoint-linearizing", "lambda": -1.0}"#).unwrap();
    assert!(neg.build(&arm(2, 0.0)).is_err());
}

/// Along the plant (19) under the controller's torque, $\dot z = [z_2, \dots, z_{4n}, v]$
/// (25)-(26) at random states (large ones too: the linearization is global), by
/// central differences of the engine's $z$ along $\dot x$.
#[test]
fn zdot_is_brunovsky_at_random_states() {
    for n in [2, 3, 4] {
        let p = arm(n, 9.81);
        let c = FlexJointLinearizing::all_poles_at(p.clone(), 3.0).unwrap();
        let mut r = Rng::new(70 + n as u64);
        for _ in 0..5 {
            let x = random_state(&mut r, n, 1.0);
            let mut tau = vec![0.0; n];
            c.control(0.0, &x, &Mode::default(), &mut tau);
            let mut xd = vec![0.0; 4 * n];
            Dynamics::<f64>::xdot(&p, 0.0, &x, &tau, &mut xd);
            let h = 1e-6 / xd.iter().map(|v| v.abs()).fold(1.0, f64::max);
            let xp: Vec<f64> = x.iter().zip(&xd).map(|(a, b)| a + h * b).collect();
            let xm: Vec<f64> = x.iter().zip(&xd).map(|(a, b)| a - h * b).collect();
            let (l, lp, lm) = (c.linearization(&x), c.linearization(&xp), c.linearization(&xm));
            let v: f64 = -(0..4 * n).map(|i| c.gains[i] * l.z[i]).sum::<f64>();
            for k in 0..4 * n {
                let dz = (lp.z[k] - lm.z[k]) / (2.0 * h);
                let e = if k + 1 < 4 * n { l.z[k + 1] } else { v };
                // central difference with a step of 1e-6 in x: truncation ~1e-12 of the third
                // derivative, bounded by 1e-5 of the local scale; rounding: the engine's z_k carries
                // ~1e-12 relative error (4n jet passes), amplified by 1/h
                let scale = l.z[k].abs().max(e.abs()).max(1.0);
                let rounding = 1e-12 * lp.z[k].abs().max(lm.z[k].abs()) / h;
                assert!((dz - e).abs() < 1e-5 * scale + rounding, "n = {n}: dz{}/dt = {dz:e} vs {e:e}", k + 1);
            }
        }
    }
}

/// Erratum E000-L1: as printed, (23)'s $X$ has $\ddot q_{1,n} = a_n - \delta_n$; the plant
/// under the partial feedback (20) has $\ddot q_{1,n} = a_n + \delta_n$.
/// Checked correct: (24)/(27) put $M_3$ in front of the $v$ term where (20)-(23) give
/// $(M_3 - M_2^T M_1^{-1} M_2)[v/\gamma_1; 0]$; the two agree because the first column
/// of $M_2$ vanishes, so both give $\ddot q_{2,1} = u_1$, $\ddot q_{2,i} = u_i$ for $i > 1$.
#[test]
fn printed_23_x_disagrees_with_the_plant_and_24_v_term_agrees() {
    for n in [2, 3] {
        let p = arm(n, 9.81);
        let c = FlexJointLinearizing::all_poles_at(p.clone(), 2.0).unwrap();
        let mut r = Rng::new(80 + n as u64);
        let (mut worst_eta, mut worst_v) = (f64::INFINITY, 0.0f64);
        for _ in 0..50 {
            let x = random_state(&mut r, n, 1.0);
            let (mut w, mut u) = (vec![0.0; n], vec![0.0; n]);
            c.backward(&x, &mut w, &mut u);
            let (eta1, _) = formulas_23(&p, &x);
            // delta_n = eta1 - a_n; the printed a_n - delta_n = eta1 - 2 delta_n
            let (m1, b) = m1_and_bias(&p, &x);
            let mut delta: Vec<f64> = (0..n).map(|i| -(b[i] + p.stiffness[i] * x[n + i])).collect();
            let mut a = m1.clone();
            assert!(solve_in_place(&mut a, &mut delta));
            let printed = eta1 - 2.0 * delta[n - 1];
            let mut xd = vec![0.0; 4 * n];
            let pf = partial_feedback::<f64, FlexJoint>(&p, &x[..2 * n], &x[2 * n..]).unwrap();
            let mut tau = vec![0.0; n];
            pf.torque(&u, &mut tau);
            Dynamics::<f64>::xdot(&p, 0.0, &x, &tau, &mut xd);
            worst_eta = worst_eta.min((printed - xd[3 * n - 1]).abs() / (1.0 + xd[3 * n - 1].abs()));
            // the v term: printed M3 e1 v versus (M3 - M2^T M1^-1 M2) e1 v, with v = 1
            let mut tau_p = tau.clone();
            for i in 0..n {
                tau_p[i] += p.m3[i][0];
            }
            let mut u1 = u.clone();
            u1[0] += 1.0;
            let mut tau_c = vec![0.0; n];
            pf.torque(&u1, &mut tau_c);
            let (mut xp, mut xc) = (vec![0.0; 4 * n], vec![0.0; 4 * n]);
            Dynamics::<f64>::xdot(&p, 0.0, &x, &tau_p, &mut xp);
            Dynamics::<f64>::xdot(&p, 0.0, &x, &tau_c, &mut xc);
            for i in 0..n {
                // the corrected term is exact up to the forward dynamics' solve: 1e-8
                assert!((xc[3 * n + i] - u1[i]).abs() < 1e-8 * (1.0 + u1[i].abs()));
            }
            let dev = (0..n).map(|i| (xp[3 * n + i] - u1[i]).abs() / (1.0 + u1[i].abs())).fold(0.0, f64::max);
            worst_v = worst_v.max(dev);
        }
        println!("n = {n}: printed (23) X misses qdd1_n by >= {worst_eta:.3e} (relative); printed (24) v-term off by <= {worst_v:.3e}");
        // a margin far above the 1e-8 agreement of the corrected form
        assert!(worst_eta > 1e-3, "n = {n}: {worst_eta}");
        // the printed M3 term is exact up to the forward dynamics' solve: 1e-8
        assert!(worst_v < 1e-8, "n = {n}: {worst_v}");
    }
}

/// $z$, $L_X^{4n} h$ and $\gamma_1$ of the engine (f64 jets) against the same
/// Taylor-mode recursion in double-double arithmetic (~32 digits, `nrfl_tests::ddjet`),
/// running the very same generic model code (`FlexJointLinearizing::backward` on
/// `DdJet`). Returns the worst relative errors (z relative to |z|).
fn engine_vs_double_double(c: &FlexJointLinearizing, x: &[f64]) -> (f64, f64, f64) {
    let n = c.plant().n_links();
    let (nq, r) = (2 * n, 4 * n);
    let flow = |u1: f64| {
        let f = |xj: &[DdJet], out: &mut [DdJet]| {
            let (mut w, mut u) = (vec![DdJet::cst(0.0); n], vec![DdJet::cst(0.0); n]);
            c.backward(xj, &mut w, &mut u);
            u[0] = DdJet::cst(u1);
            out[..nq].copy_from_slice(&xj[nq..]);
            out[nq..nq + n].copy_from_slice(&w);
            out[nq + n..].copy_from_slice(&u);
        };
        let x0: Vec<Dd> = x.iter().map(|&v| Dd::new(v)).collect();
        dd_flow_jets(&f, &x0, r)[0]
    };
    let (h0, h1) = (flow(0.0), flow(1.0));
    let z: Vec<f64> = (0..r).map(|k| h0.c[k].dd_mul(dd_factorial(k)).to_f64()).collect();
    let lf = h0.c[r].dd_mul(dd_factorial(r)).to_f64();
    let g = h1.c[r].dd_sub(h0.c[r]).dd_mul(dd_factorial(r)).to_f64();
    let l = c.linearization(x);
    let zn = z.iter().map(|v| v * v).sum::<f64>().sqrt();
    let ez = (0..r).map(|i| (l.z[i] - z[i]).powi(2)).sum::<f64>().sqrt() / zn;
    (ez, ((l.lf_r - lf) / lf).abs(), ((l.gamma1 - g) / g).abs())
}

/// The engine's 16th-order jets are accurate for n = 4 at the states a well-tuned run
/// visits: against double-double, z and $L_X^{4n}h$ agree to 1e-11 relative and $\gamma_1$
/// to 1e-8 (measured 1e-10 for n = 4) at random states of size 1 (n = 2, 3, 4). What degrades is the state size: at the
/// velocities of 1e3-1e5 rad/s that the peaking transient of all poles at -6 produces
/// (docs/errata.md, the linearization paper, "n = 4"), the same comparison gave z errors up to 2e-5
/// (measured along that run; rounding grows with the powers of the velocities that
/// cancel in $\eta_k$), while at size 1 the measured worst z error is ~1e-14.
#[test]
fn engine_jets_match_double_double() {
    for n in [2, 3, 4] {
        let p = arm(n, 9.81);
        let c = FlexJointLinearizing::all_poles_at(p.clone(), 1.0).unwrap();
        let mut r = Rng::new(90 + n as u64);
        let mut worst = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..4 {
            let x = random_state(&mut r, n, 1.0);
            let (ez, el, eg) = engine_vs_double_double(&c, &x);
            worst = (worst.0.max(ez), worst.1.max(el), worst.2.max(eg));
        }
        println!(
            "n = {n}: engine vs double-double, worst relative error: z {:.1e}, L^4n h {:.1e}, gamma1 {:.1e}",
            worst.0, worst.1, worst.2
        );
        // z, L^4n h: 4n passes of O(n^4) jet products in f64, measured <= 2.5e-13; 1e-11.
        // gamma1 is the difference of the order-4n coefficients of two flows (u1 = 1 and 0),
        // which cancel: measured 2.4e-13, 1.2e-12, 1.0e-10 for n = 2, 3, 4; 1e-8 (u1 then
        // carries 1e-8 relative error, 100x below the run tests' 1e-6)
        assert!(worst.0 < 1e-11 && worst.1 < 1e-11 && worst.2 < 1e-8, "n = {n}: {worst:?}");
    }
}

/// The closed-loop poles for the 4-link arm (gravity 0): the spectrum of the field $X$
/// of (23) linearized at rest, $\pm 5.32 \pm 19.37i$, $\pm 1.62 \pm 0.91i$, $\pm 0.72 \pm 1.98i$,
/// $\pm 39.13i$, $0, 0$ (a Hamiltonian spectrum: the undamped springs under the backward
/// solution), mirrored into the left half-plane, the slow pairs moved to $|\mathrm{Re}| \ge 2$,
/// the spring pair $\pm 39.13i$ damped to $-8 \pm 38.3i$ and the double zero placed at $-3$.
/// Keeping the fast poles at the spring frequencies is what avoids the peaking of all
/// poles at $-6$ (errata, the linearization paper, n = 4): $z_k(0) \sim \omega^{k-1}|x(0)|$ with
/// $\omega$ up to 39 rad/s, and a chain with slow poles turns that into $|x| \sim 10^3$-$10^5$.
pub const N4_POLES: [(f64, f64); 16] = [
    (-5.3, 19.4),
    (-5.3, -19.4),
    (-5.3, 19.4),
    (-5.3, -19.4),
    (-2.5, 1.0),
    (-2.5, -1.0),
    (-2.5, 1.0),
    (-2.5, -1.0),
    (-2.0, 2.0),
    (-2.0, -2.0),
    (-2.0, 2.0),
    (-2.0, -2.0),
    (-3.0, 0.0),
    (-3.0, 0.0),
    (-8.0, 38.3),
    (-8.0, -38.3),
];

/// One closed-loop run of the n-link arm (gravity 0) under the gains of `poles` from a
/// random start as in [`brunovsky_run`]; $z(t)$ against the exact solution of the linear
/// chain (the matrix exponential in double-double, [`ChainSolution`]).
/// Returns the summary, the worst relative z error and the largest |x|.
fn chain_run(n: usize, poles: &[(f64, f64)], seed: u64) -> (nrfl_sim::RunSummary, f64, f64) {
    let p = arm(n, 0.0);
    let gains = gains_from_poles(poles).unwrap();
    let c = FlexJointLinearizing::new(p.clone(), gains.clone()).unwrap();
    let mut r = Rng::new(seed);
    let mut x0 = random_state(&mut r, n, 0.01);
    for i in 0..n {
        x0[i] *= 5.0;
        x0[n + i] = x0[i] + 0.2 * x0[n + i];
    }
    let mut z0 = vec![0.0; 4 * n];
    nrfl_core::Coordinates::transform(&c, &x0, &mut z0);
    let d0 = x0.iter().map(|v| v * v).sum::<f64>().sqrt();
    let cfg =
        SimConfig { t_end: 40.0, rtol: 1e-11, atol: 1e-13, converge_tol: Some(1e-6 * d0), output_dt: Some(0.25), ..Default::default() };
    let norm = z0.iter().map(|v| v * v).sum::<f64>().sqrt();
    let mut exact = ChainSolution::new(&z0, &gains);
    let (mut worst, mut xmax) = (0.0f64, 0.0f64);
    let mut z = vec![0.0; 4 * n];
    let s = simulate(&SimProblem { plant: &p, controller: &c, x0: &x0, t0: 0.0 }, &cfg, &mut |rec| {
        nrfl_core::Coordinates::transform(&c, rec.x, &mut z);
        let zl = exact.at(rec.t);
        let err = (0..4 * n).map(|i| (z[i] - zl[i]).powi(2)).sum::<f64>().sqrt();
        worst = worst.max(err / norm);
        xmax = xmax.max(rec.x.iter().fold(0.0, |a: f64, v| a.max(v.abs())));
    })
    .unwrap();
    println!(
        "n = {n}, poles {:?}...: {:?} at t = {:.2}, final |x| = {:.2e} (start {d0:.2e}), max |x| {xmax:.2e}, worst rel z error {worst:.2e}, max |tau| {:.3}, {} steps",
        &poles[..2],
        s.outcome,
        s.t_final,
        s.final_norm,
        s.max_abs_input,
        s.n_steps
    );
    (s, worst, xmax)
}

/// n = 4 (relative degree 16, the engine's maximum order): from random starts the closed
/// loop with [`N4_POLES`] converges and $z(t)$ is the exact solution of the linear chain
/// (25)-(26) to 1e-6 relative to |z(0)|, without the peaking of slow poles (|x| stays
/// below 10, torques below 15 N m; all poles at -6 gave |x| up to 3e5 and 9e6 N m from
/// the same starts).
#[test]
fn closed_loop_n4_is_the_linear_chain_and_converges() {
    let runs: Vec<_> = std::thread::scope(|sc| {
        let h: Vec<_> = [1u64, 2, 3].iter().map(|&seed| sc.spawn(move || chain_run(4, &N4_POLES, seed))).collect();
        h.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (s, worst, xmax) in runs {
        assert_eq!(s.outcome, Outcome::Converged, "{s:?}");
        // measured 2.6e-11-1.3e-10 (rtol 1e-11 over 2600-5200 steps, z read through 16 jet
        // passes); 1e-6 is the issue's requirement
        assert!(worst < 1e-6, "worst relative z error {worst:e}");
        // starts of size ~0.1; measured max |x| 0.66-8.6 (a velocity), max |tau| 3.5-14.7 N m:
        // a factor ~3 above the measured worst, far below the 1e3-3e5 of the peaking runs
        assert!(xmax < 30.0 && s.max_abs_input < 50.0, "max |x| {xmax}, max |tau| {}", s.max_abs_input);
    }
}

/// The compiled cascade input (traced once from the jet code, the gains as
/// tape inputs) equals the jet code at random states, `==` (the tape performs
/// the jet code's `f64` operations on the same operands in the same order;
/// only signs of zeros may differ, which `==` identifies), and the controller's
/// torque is the partial feedback (21) of the jet code's $u$: on the 3-link arm
/// of `scenarios/flexjoint3-linearizing.toml` with its automatic design, and
/// on 2- and 4-link arms with gravity, with the gains changed after building
/// (the tape takes them as inputs).
#[test]
fn compiled_cascade_input_is_the_jet_law() {
    let fj3 = nrfl_tests::flexjoint3_scenario_plant(0.0);
    let scenario = nrfl_controllers::linearizing::flexjoint::FlexJointLinearizingSpec::default().build_with_design(&*fj3).unwrap().0;
    let mut cases = vec![("flexjoint3-linearizing", scenario)];
    for n in [2, 4] {
        let mut c = FlexJointLinearizing::all_poles_at(arm(n, 9.81), 3.0).unwrap();
        c.gains.iter_mut().enumerate().for_each(|(i, g)| *g *= 1.0 + 0.01 * i as f64);
        cases.push(("arm with gravity", c));
    }
    let mut r = Rng::new(9000);
    for (what, c) in &cases {
        let n = c.plant().n_links();
        let law = c.compiled().expect("the law is straight-line code: it traces");
        assert_eq!((law.n_inputs(), law.n_outputs()), (8 * n, n));
        println!("{what}, n = {n}: {}", law.stats());
        println!("{what}, whole law: {}", c.compiled_torque().expect("the whole law traces").stats());
        let mut states = Vec::new();
        for round in 0..20 {
            let x = if round == 0 { c.rest() } else { random_state(&mut r, n, 0.5) };
            let mut jets = vec![0.0; n];
            c.cascade_input(&x, &mut jets);
            assert!(jets.iter().all(|v| v.is_finite()), "{what}, {x:?}: {jets:?}");
            let xl: Vec<f64> = x.iter().chain(&c.gains).copied().collect();
            let mut u = vec![f64::NAN; n];
            law.eval(&xl, &mut u);
            assert_eq!(u, jets, "{what}, state {x:?}");
            // the whole law's torque is (21) of the jet code's u in its explicit form,
            // `==`, and the general partial feedback's to rounding (two elimination
            // orders on O(1e2) terms: 1e-10 relative)
            let mut tau = vec![f64::NAN; n];
            c.control(0.0, &x, &Mode::default(), &mut tau);
            let mut want = vec![f64::NAN; n];
            nrfl_models::flexjoint::flex_plant_input(c.plant(), &x, &jets, &mut want);
            assert_eq!(tau, want, "{what}, state {x:?}");
            let mut general = vec![f64::NAN; n];
            partial_feedback::<f64, FlexJoint>(c.plant(), &x[..2 * n], &x[2 * n..]).unwrap().torque(&jets, &mut general);
            for k in 0..n {
                assert!((tau[k] - general[k]).abs() <= 1e-10 * (1.0 + general[k].abs()), "{what}, {x:?}: {tau:?} vs {general:?}");
            }
            states.push(x);
        }
        // on lanes, each lane is the f64 law bit for bit
        nrfl_tests::assert_lanes_match_f64(what, c, &states);
    }
}

/// The planned path (`regulation = "path"`) on the 2-link arm with gravity, from
/// a start with the springs unloaded: $z(t)$ follows $(r, \dot r, \dots, r^{(7)})$ of
/// the latched path, the x-space run checked against the z-space reference at
/// every output sample, and the arm is at rest once the horizon ends.
#[test]
fn planned_path_keeps_the_chain_error_at_zero() {
    use nrfl_controllers::backstepping::design::{Horizon, MODE_PATH, latched_path, reference_jet};
    let p = arm(2, 9.81);
    let (c, _) = nrfl_controllers::linearizing::flexjoint::FlexJointLinearizingSpec::default().build_with_design(&p).unwrap();
    let c = c.with_path(Horizon::LeastPeak).unwrap();
    let xe = c.equilibrium().unwrap();
    let mut x0 = xe.clone();
    x0[0] += 0.2;
    x0[1] -= 0.1;
    x0[2] += 0.2; // q2 = q1 + the gravity deflection: springs carry what they carried at rest
    x0[3] -= 0.1;
    let m0 = c.switching().unwrap().initial_mode(0.0, &x0);
    assert_eq!(m0.id, MODE_PATH);
    let (_, horizon, q) = latched_path(&m0, 8).unwrap();
    let q = q.to_vec();
    let cfg =
        SimConfig { t_end: horizon + 1.0, rtol: 1e-11, atol: 1e-13, converge_tol: Some(0.0), output_dt: Some(0.01), ..Default::default() };
    let (mut err, mut scale) = ([0.0f64; 8], [0.0f64; 8]);
    let summary = simulate(&SimProblem { plant: &p, controller: &c, x0: &x0, t0: 0.0 }, &cfg, &mut |r| {
        let z = c.linearization(r.x).z;
        let rj = reference_jet(&q, 0.0, 0.0, horizon, r.t, 9);
        for k in 0..8 {
            err[k] = err[k].max((z[k] - rj.derivative(k)).abs());
            scale[k] = scale[k].max(z[k].abs());
        }
    })
    .unwrap();
    assert_eq!(summary.outcome, Outcome::Horizon);
    // the error obeys the stable chain from e(0) = 0 (path matches z(0) to ~1e-13
    // relative); what remains is the integrator's local error (rtol 1e-11) fed
    // through z's high derivatives: measured <= 4e-9 of each coordinate's own range
    for k in 0..8 {
        assert!(err[k] <= 1e-7 * scale[k].max(1e-9), "z{}: error {:e} of range {:e}", k + 1, err[k], scale[k]);
    }
    let dist = summary.final_state.iter().zip(&xe).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(dist < 1e-6, "after the horizon the arm rests at the equilibrium: off by {dist:e}");
}

/// `TorqueModel`'s prediction of the torque along a path against the
/// controller's real torque along the run (a second route: central differences of
/// the f64 law and of $\Phi$, inverted, against the nonlinear closed loop), from a
/// start small enough for the linearization: the difference is second order.
#[test]
fn torque_model_predicts_the_path_torque_near_rest() {
    use nrfl_controllers::backstepping::design::{Horizon, latched_path, reference_jet};
    let p = arm(3, 9.81);
    let (c, _) = nrfl_controllers::linearizing::flexjoint::FlexJointLinearizingSpec::default().build_with_design(&p).unwrap();
    let tm = c.torque_model();
    let c = c.with_path(Horizon::Fixed(3.0)).unwrap();
    let xe = c.equilibrium().unwrap();
    let mut x0 = xe.clone();
    for (i, d) in [1e-3, -5e-4, 3e-4].into_iter().enumerate() {
        x0[i] += d;
        x0[3 + i] += d;
    }
    let mode = c.switching().unwrap().initial_mode(0.0, &x0);
    let (_, horizon, q) = latched_path(&mode, 12).unwrap();
    let q = q.to_vec();
    let cfg = SimConfig { t_end: horizon, rtol: 1e-11, atol: 1e-14, converge_tol: Some(0.0), output_dt: Some(0.02), ..Default::default() };
    let (mut diff, mut dev) = (0.0f64, 0.0f64);
    let mut pred = [0.0; 3];
    simulate(&SimProblem { plant: &p, controller: &c, x0: &x0, t0: 0.0 }, &cfg, &mut |r| {
        let rj = reference_jet(&q, 0.0, 0.0, horizon, r.t, 13);
        let z: Vec<f64> = (0..12).map(|k| rj.derivative(k)).collect();
        tm.torque(&z, rj.derivative(12), &mut pred);
        for i in 0..3 {
            diff = diff.max((r.u[i] - pred[i]).abs());
            dev = dev.max((pred[i] - tm.tau_e[i]).abs());
        }
    })
    .unwrap();
    assert!(dev > 0.0);
    // starts of 1e-3 rad: the quadratic terms are ~1e-3 of the linear ones (measured
    // 1.9e-3); 1e-2 leaves room for the path's excursions, a wrong G or g_v misses by O(1)
    assert!(diff <= 1e-2 * dev, "predicted vs real torque: {diff:e} of a deviation {dev:e}");
}
