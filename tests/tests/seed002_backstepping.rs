//! The backstepping paper, section 4: the 2-link flexible-joint robot (22) under the
//! triangulating feedback (32) (corrected) and integrator backstepping on the
//! chain (31)/(33) (corrected).

use std::f64::consts::PI;

use nrfl_controllers::backstepping::flexjoint2::{
    DEFAULT_GAIN, FlexJoint2Backstepping, chain_rhs, chain_state, eta, eta1_as_printed, rho, torque, torque_32_as_printed, torque_generic,
};
use nrfl_core::mechanics::forward_dynamics;
use nrfl_core::{Control, ControllerSpec, Error};
use nrfl_models::{FlexJoint2, PprRobot};
use nrfl_sim::{Outcome, SimConfig, SimProblem, simulate};
use nrfl_tests::Rng;

const X0: [f64; 8] = [0.0, PI / 4.0, 0.0, PI / 8.0, 0.0, 0.0, 0.0, 0.0];

struct Run {
    t: Vec<f64>,
    x: Vec<Vec<f64>>,
    u: Vec<Vec<f64>>,
    summary: nrfl_sim::RunSummary,
}

fn run(c: &FlexJoint2Backstepping, t_end: f64) -> Run {
    let plant = FlexJoint2::default();
    // the equilibrium is not the origin (q22 = p7/k2): no norm-based stop, the tests check the end state
    let cfg = SimConfig { t_end, rtol: 1e-10, atol: 1e-12, converge_tol: Some(0.0), output_dt: Some(0.01), ..Default::default() };
    let p = SimProblem { plant: &plant, controller: c, x0: &X0, t0: 0.0 };
    let (mut t, mut x, mut u) = (Vec::new(), Vec::new(), Vec::new());
    let summary = simulate(&p, &cfg, &mut |r| {
        t.push(r.t);
        x.push(r.x.to_vec());
        u.push(r.u.to_vec());
    })
    .unwrap();
    Run { t, x, u, summary }
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()
}

/// Convergence on the full model (22) from the paper's start to
/// q_e = [0, 0, 0, p7/k2] with tau -> [0, p7].
#[test]
fn converges_to_the_equilibrium_on_the_full_model() {
    let plant = FlexJoint2::default();
    let c = FlexJoint2Backstepping::new(&plant, [DEFAULT_GAIN; 8]).unwrap();
    let r = run(&c, 30.0);
    assert_eq!(r.summary.outcome, Outcome::Horizon, "{:?}", r.summary.outcome);
    let xe = c.equilibrium();
    let err = dist(&r.summary.final_state, &xe);
    // first time the state stays within 1e-3 of x_e
    let t_conv = r.t.iter().zip(&r.x).rev().take_while(|(_, x)| dist(x, &xe) < 1e-3).last().map(|(t, _)| *t).unwrap_or(f64::NAN);
    let peak = |k: usize| r.u.iter().map(|u| u[k].abs()).fold(0.0, f64::max);
    let tau_end = r.u.last().unwrap();
    println!(
        "c = {DEFAULT_GAIN}: final |x - x_e| = {err:.3e}, within 1e-3 from t = {t_conv:.2} s, peak |tau1| = {:.2}, peak |tau2| = {:.2}, tau(T) = {tau_end:?}",
        peak(0),
        peak(1)
    );
    // V(0) ~ 2.5e7 decays at least like exp(-2 c t) = exp(-240) at t = 30, so the error is
    // at the integrator's tolerance level; 1e-6 leaves margin over rtol 1e-10 on O(1) states
    assert!(err < 1e-6, "final error {err:e}");
    assert!((tau_end[1] - plant.p7).abs() < 1e-4 * plant.p7, "tau2(T) = {}", tau_end[1]);
    assert!(tau_end[0].abs() < 1e-4 * plant.p7, "tau1(T) = {}", tau_end[0]);
    assert!(t_conv < 10.0, "t_conv = {t_conv}");
    // physically sensible: a few times the gravity torque p7 = 50 (measured 12.7 and 119.8)
    assert!(peak(0) < 50.0 && peak(1) < 150.0, "peaks {} {}", peak(0), peak(1));
}

/// V decreases at every recorded point, and at least as fast as exp(-2 min c t).
#[test]
fn lyapunov_function_decreases_along_the_run() {
    let plant = FlexJoint2::default();
    let c = FlexJoint2Backstepping::new(&plant, [DEFAULT_GAIN; 8]).unwrap();
    let r = run(&c, 10.0);
    let v: Vec<f64> = r.x.iter().map(|x| c.lyapunov(x)).collect();
    let v0 = v[0];
    for k in 1..v.len() {
        // rounding: V is a sum of squares of z_i of size up to ~sqrt(2 V0); the chain
        // coordinates carry ~1e-10 relative integration error, so allow 1e-9 V0 absolute
        assert!(v[k] <= v[k - 1] + 1e-9 * v0, "V rose at t = {}: {} -> {}", r.t[k], v[k - 1], v[k]);
        let bound = v0 * (-2.0 * DEFAULT_GAIN * r.t[k]).exp();
        assert!(v[k] <= bound * (1.0 + 1e-6) + 1e-9 * v0, "V({}) = {} above the bound {bound}", r.t[k], v[k]);
    }
    println!("V(0) = {v0:.4e}, V(10) = {:.4e}", v.last().unwrap());
}

/// The chain (33) holds on the full model (22) under the corrected (32), and the explicit
/// torque agrees with the generic partial-feedback construction at random states.
#[test]
fn corrected_32_and_33_agree_with_the_generic_partial_feedback() {
    let plant = FlexJoint2::default();
    let (e1, e2) = eta(&plant);
    let mut rng = Rng::new(2002);
    for _ in 0..200 {
        let x = rng.vec(&[3.0, 3.0, 3.0, 3.0, 5.0, 5.0, 5.0, 5.0]);
        let v = 100.0 * rng.uniform() - 50.0;
        let te = torque(&plant, &x, v);
        let tg = torque_generic(&plant, &x, v).unwrap();
        // torques up to ~1e4 from a 4x4 solve with condition ~10: 1e-10 relative is many roundings
        let scale = 1.0 + te[0].abs().max(te[1].abs());
        assert!((te[0] - tg[0]).abs() < 1e-10 * scale && (te[1] - tg[1]).abs() < 1e-10 * scale, "{te:?} vs {tg:?} at {x:?}");
        let mut qdd = [0.0; 4];
        assert!(forward_dynamics(&plant, &x[..4], &x[4..], &te, &mut qdd));
        let xi = chain_state(&x);
        let f = chain_rhs(&plant, &xi, v);
        let (r1, r2) = rho(&plant, &xi);
        let want = [(qdd[0], f[1]), (qdd[1], f[3]), (qdd[3], f[5]), (qdd[2], f[7])];
        let s = 1.0 + f.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (k, (got, w)) in want.iter().enumerate() {
            assert!((got - w).abs() < 1e-10 * s, "chain row {k}: {got} vs {w} at {x:?}");
        }
        assert!((f[3] - (r1 + e1 * x[3])).abs() < 1e-12 * s && (f[5] - (r2 + e2 * x[2])).abs() < 1e-12 * s);
    }
}

/// Errata evidence: the printed eta1 of (31) and the printed M3[0;1]v of (32) are wrong.
#[test]
fn printed_31_eta1_and_32_disagree_with_the_model() {
    let plant = FlexJoint2::default();
    let mut rng = Rng::new(2003);
    let mut worst_eta = f64::INFINITY;
    let mut worst_32 = f64::INFINITY;
    for _ in 0..50 {
        let mut x = rng.vec(&[2.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0, 3.0]);
        x[3] = x[3].signum() * (0.2 + x[3].abs()); // q22 away from 0 so the eta1 term is visible
        let v = (5.0 + 20.0 * rng.uniform().abs()).copysign(rng.uniform()); // |v| >= 5 so the M3 column is visible
        let mut qdd = [0.0; 4];
        assert!(forward_dynamics(&plant, &x[..4], &x[4..], &torque(&plant, &x, v), &mut qdd));
        let (r1, _) = rho(&plant, &chain_state(&x));
        // q12'' = rho1 + eta1 q22: the printed eta1 = 1/p3 misses (k2 - 1)/p3 * q22 (>= 0.2 * 199/2)
        let printed = r1 + eta1_as_printed(&plant) * x[3];
        worst_eta = worst_eta.min((qdd[1] - printed).abs());
        // (32) as printed: q21'' is not v (tau1 lacks p5 v), q22'' picks up v
        let mut qp = [0.0; 4];
        assert!(forward_dynamics(&plant, &x[..4], &x[4..], &torque_32_as_printed(&plant, &x, v), &mut qp));
        worst_32 = worst_32.min((qp[2] - v).abs());
    }
    println!("smallest |q12'' - printed (31)| = {worst_eta:.3}, smallest |q21'' - v| under printed (32) = {worst_32:.3}");
    assert!(worst_eta > 10.0, "{worst_eta}");
    assert!(worst_32 > 4.9, "{worst_32}");
}

#[test]
fn spec_builds_only_for_flexjoint2_and_checks_gains() {
    let plant = FlexJoint2::default();
    let spec: Box<dyn ControllerSpec> = serde_json::from_str(r#"{"type": "backstepping", "c": 1.5}"#).unwrap();
    let c = spec.build(&plant).unwrap();
    assert_eq!((c.n_states(), c.n_inputs()), (8, 2));
    let spec: Box<dyn ControllerSpec> = serde_json::from_str(r#"{"type": "backstepping", "gains": [1, 2, 3, 4, 5, 6, 7, 8]}"#).unwrap();
    assert!(spec.build(&plant).is_ok());
    let spec: Box<dyn ControllerSpec> = serde_json::from_str(r#"{"type": "backstepping"}"#).unwrap();
    assert!(spec.build(&plant).is_ok());
    let bad = [
        r#"{"type": "backstepping", "gains": [1, 2, 3]}"#,
        r#"{"type": "backstepping", "c": -1}"#,
        r#"{"type": "backstepping", "c": 1, "gains": [1, 1, 1, 1, 1, 1, 1, 1]}"#,
        r#"{"type": "backstepping", "gains": [1, 1, 1, 0, 1, 1, 1, 1]}"#,
    ];
    for b in bad {
        let spec: Box<dyn ControllerSpec> = serde_json::from_str(b).unwrap();
        assert!(spec.build(&plant).is_err(), "{b}");
    }
    assert!(serde_json::from_str::<Box<dyn ControllerSpec>>(r#"{"type": "backstepping", "k": 1}"#).is_err());
    let spec: Box<dyn ControllerSpec> = serde_json::from_str(r#"{"type": "backstepping"}"#).unwrap();
    match spec.build(&PprRobot::default()) {
        Err(Error::NotApplicable(m)) => assert!(m.contains("flexjoint2"), "{m}"),
        other => panic!("expected NotApplicable, got {other:?}"),
    }
    let no_coupling = FlexJoint2 { p4: 0.0, ..Default::default() };
    assert!(matches!(spec.build(&no_coupling), Err(Error::NotApplicable(_))));
    let _ = c;
}

/// V' = -sum c_i z_i^2 at random states: the closed-loop derivative of V by a
/// central difference along the full model agrees (h = 1e-5: O(h^2) truncation).
#[test]
fn lyapunov_derivative_matches_the_design() {
    let plant = FlexJoint2::default();
    let c = FlexJoint2Backstepping::new(&plant, [1.0, 2.0, 3.0, 2.0, 1.5, 2.5, 2.0, 1.0]).unwrap();
    let mut rng = Rng::new(2004);
    for _ in 0..20 {
        let x = rng.vec(&[0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]);
        let f = |x: &[f64]| {
            let mut out = [0.0; 8];
            let mut u = [0.0; 2];
            c.control(0.0, x, &nrfl_core::Mode::default(), &mut u);
            nrfl_core::Dynamics::<f64>::xdot(&plant, 0.0, x, &u, &mut out);
            out
        };
        let fd = nrfl_tests::rate_along(|x: &[f64]| f(x).to_vec(), |x: &[f64]| c.lyapunov(x), &x, 1e-5);
        let want = c.lyapunov_rate(&x);
        // the straight-line step is the flow to O(h^2); V ~ 1e4, so rounding ~1e-12 * 1e4 / 1e-5 ~ 1e-3
        assert!((fd - want).abs() < 1e-4 * want.abs() + 1e-2, "{fd} vs {want}");
    }
}

/// The unit-coupling gains the table of peaks was made from: every gain of
/// the table converges to q_e, the torque settles on the gravity hold
/// $\tau = (0, p_7)$, and c = 4 (the value the shipped scenarios set) has the
/// smallest peak of $|\tau_2|$ (c = 2 peaks an order of magnitude higher).
#[test]
fn unit_coupling_gains_converge_and_four_peaks_lowest() {
    let plant = FlexJoint2::default();
    let mut peaks = Vec::new();
    for c in [2.0, 3.0, 4.0] {
        let ctl = FlexJoint2Backstepping::new(&plant, [c; 8]).unwrap();
        let r = run(&ctl, 40.0);
        let xe = ctl.equilibrium();
        let peak = |k: usize| r.u.iter().map(|u| u[k].abs()).fold(0.0, f64::max);
        let err = dist(&r.summary.final_state, &xe);
        // 40 s at rate >= 2: the error is at the integration tolerance (~1e-12)
        assert!(err < 1e-9, "c = {c}: final error {err:e}");
        let last = r.u.last().unwrap();
        assert!(last[0].abs() < 1e-6 && (last[1] - plant.p7).abs() < 1e-6, "c = {c}: final torque {last:?}");
        peaks.push((c, peak(1)));
    }
    let lowest = peaks.iter().copied().fold((0.0, f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
    assert_eq!(lowest.0, 4.0, "peaks of |tau2|: {peaks:?}");
    assert!(peaks[0].1 > 10.0 * lowest.1, "c = 2 peaks far higher: {peaks:?}");
}
