//! The chained-form paper: the paper's printed claims checked against its own definitions
//! (docs/errata.md). Where the paper and the check disagree, the check wins.

use nrfl_controllers::certificates::chained::Certificate;
use nrfl_controllers::linearizing::chained::ChainedLinearizing;
use nrfl_controllers::via_form::on_chained_form;
use nrfl_core::lie::decoupling;
use nrfl_core::{Jet, NormalForm, Scalar};
use nrfl_models::{Chained, PprRobot};
use nrfl_sim::{Outcome, SimConfig, SimProblem, simulate};
use nrfl_tests::Rng;
use std::f64::consts::PI;

const PRINTED_X0_1: [f64; 6] = [5.50, -2.50, -2.20, 0.00, 1.00, 0.00];
const PRINTED_X0_2: [f64; 6] = [0.029, 0.0, 0.714, 0.0, 4.949, 0.0];
const Q0_1: [f64; 6] = [0.93, 5.43, -0.40 * PI, 0.0, 2.50, 0.0];
const Q0_2: [f64; 6] = [5.0, 0.0, PI / 4.0, 0.0, 0.0, 0.0];

fn chained_of(robot: &PprRobot, q: &[f64; 6]) -> [f64; 6] {
    let mut y = [0.0; 6];
    assert!(robot.to_form(q, &mut y));
    y
}

/// E001-10: neither printed start is in D or in W; (25) reaches x5 = 0, and the
/// simulated stop time equals the first positive root of the exact z3(t).
#[test]
fn printed_initial_states_are_not_in_d_nor_w() {
    let cert = Certificate::new(1.0);
    let robot = PprRobot::default();
    let cases = [
        ("printed x0 #1", PRINTED_X0_1),
        ("printed x0 #2", PRINTED_X0_2),
        ("Table-1 image of q0 #1", chained_of(&robot, &Q0_1)),
        ("Table-1 image of q0 #2", chained_of(&robot, &Q0_2)),
    ];
    let law = ChainedLinearizing::all_poles_at(1.0).unwrap();
    let plant = Chained::second_order();
    let cfg = SimConfig { t_end: 30.0, rtol: 1e-10, atol: 1e-13, ..Default::default() };
    let mut times = Vec::new();
    for (what, x0) in cases {
        let m = cert.classify(&x0);
        assert!(!m.in_d && !m.in_w, "{what}: {m:?}");
        let ts = m.singular_time.unwrap();
        let s = simulate(&SimProblem { plant: &plant, controller: &law, x0: &x0, t0: 0.0 }, &cfg, &mut |_| {}).unwrap();
        assert!(matches!(s.outcome, Outcome::Singular { .. }), "{what}: {:?}", s.outcome);
        // the run stops at |z3|/|z| = 1e-4, just before the root
        assert!(s.t_final <= ts && s.t_final > ts - 0.01, "{what}: stopped {} vs root {ts}", s.t_final);
        times.push(ts);
    }
    // printed #1 reaches the surface at 13.25 s, the Table-1 image of q0 #1 at 1.22 s, #2 at 1.97 s
    assert!((times[0] - 13.25).abs() < 0.01 && (times[2] - 1.222).abs() < 0.01 && (times[1] - 1.966).abs() < 0.01, "{times:?}");
}

/// The PPR robot itself from the printed q0 #1 under (25) stops at the same time.
#[test]
fn ppr_from_printed_q0_reaches_the_singular_surface() {
    let robot = PprRobot::default();
    let c = on_chained_form(&robot, ChainedLinearizing::all_poles_at(1.0).unwrap(), "t").unwrap();
    let cfg = SimConfig { rtol: 1e-10, atol: 1e-13, ..Default::default() };
    let s = simulate(&SimProblem { plant: &robot, controller: c.as_ref(), x0: &Q0_1, t0: 0.0 }, &cfg, &mut |_| {}).unwrap();
    let ts = Certificate::new(1.0).classify(&chained_of(&robot, &Q0_1)).singular_time.unwrap();
    assert!(matches!(s.outcome, Outcome::Singular { .. }), "{:?}", s.outcome);
    assert!((s.t_final - ts).abs() < 0.01, "{} vs {ts}", s.t_final);
}

/// E001-8: with Table 1, a6 = 0 and the printed chained states are not the images
/// of the printed q0; d3 = 0.5 instead of 1 reproduces x0 #2 (and #1 up to the sign of x2).
#[test]
fn printed_chained_states_need_d3_one_half() {
    let table1 = PprRobot::default();
    let y2 = chained_of(&table1, &Q0_2);
    assert!((y2[2] - PRINTED_X0_2[2]).abs() > 0.04 && (y2[4] - PRINTED_X0_2[4]).abs() > 0.04);
    let half = PprRobot { d3: 0.5, ..Default::default() };
    let k = half.constants();
    assert!((k.a5 - 5.0 / 7.0).abs() < 1e-12 && (k.a6 - 1.0 / 14.0).abs() < 1e-12);
    let y2 = chained_of(&half, &Q0_2);
    for i in 0..6 {
        // printed with three decimals
        assert!((y2[i] - PRINTED_X0_2[i]).abs() < 1e-3, "x0 #2 [{i}]: {} vs {}", y2[i], PRINTED_X0_2[i]);
    }
    let y1 = chained_of(&half, &Q0_1);
    for i in [0, 2, 3, 4, 5] {
        // printed with two decimals
        assert!((y1[i] - PRINTED_X0_1[i]).abs() < 6e-3, "x0 #1 [{i}]: {} vs {}", y1[i], PRINTED_X0_1[i]);
    }
    assert!((y1[1] + PRINTED_X0_1[1]).abs() < 1e-12, "x2 = +2.5 from dq0 = (0, 2.5, 0)");
}

/// (31)'s printed v1, v2 (with rho1, rho2) agree with solving (30); E001-2: the
/// "in summary" map agrees in its q3'^2 and Fx terms but not in its Fy terms.
#[test]
fn printed_input_maps_against_the_dynamics() {
    let p = PprRobot { d3: 0.5, ..Default::default() }; // a6 != 0, so no term vanishes
    let k = p.constants();
    let (a1, a2, a3, a4, a5, a6, l3) = (k.a1, k.a2, k.a3, k.a4, k.a5, k.a6, p.l3);
    let mut r = Rng::new(21);
    let mut fy_mismatch = 0;
    for _ in 0..100 {
        let q3 = 1.2 * r.uniform();
        let x = [r.uniform(), r.uniform(), q3, r.uniform(), r.uniform(), 2.0 * r.uniform()];
        let (s3, c3) = q3.sin_cos();
        let dq3s = x[5] * x[5];
        let rho1 = -a1 * a2 * a3 + a1 * a4 * a4 - a1 * a4 * a4 * c3 * c3 + a4 * a4 * a2 * c3 * c3;
        let rho2 = -a1 * a2 * a3 + a1 * a4 * a4 * s3 * s3 + a2 * a4 * a4 * c3 * c3;
        let f = [3.0 * r.uniform(), 3.0 * r.uniform()];
        let v1 = (a4 * a4 - a1 * a3) * a4 * c3 * dq3s / rho1
            + (a4 * a1 * l3 * s3 * s3 + a4 * a4 * c3 * c3 - a1 * a3) / rho1 * f[0]
            + (a4 - a1 * l3) * a4 * s3 * c3 / rho1 * f[1];
        let v2 =
            (a2 - a1) * a4 * a4 * s3 * c3 * dq3s / rho2 + (a2 * l3 - a4) * a1 * s3 / rho2 * f[0] + (a4 - a1 * l3) * a2 * c3 / rho2 * f[1];
        let acc = p.accelerations(&x, &f);
        assert!((v1 - acc[1]).abs() < 1e-11 * (1.0 + v1.abs()) && (v2 - acc[2]).abs() < 1e-11 * (1.0 + v2.abs()));

        let summary = |f: [f64; 2]| {
            let a7 = a2 * a6 + a4 * a5;
            let a8 = (a2 * l3 - a4) / (c3 * c3);
            let a9 = a2 * a6 * l3 + a4 * a5 * l3 - a4 * a6;
            let u1 = (a4 * a4 - a1 * a3) * a7 * c3 * dq3s / (a5 * rho2)
                + ((a4 * a4 * c3 * c3 - a1 * a3) * a5 + a1 * a9 * s3 * s3) / (a5 * rho2) * f[0]
                + (s3 * c3 * a7 * a4 - a1 * l3) / (a5 * rho2) * f[1];
            let u2 = a5 * a4 * a4 * c3 * s3 * (a2 - a1) * dq3s / (c3 * c3 * rho2)
                + 2.0 * a5 * s3 / c3.powi(3) * dq3s
                + a1 * a5 * a8 * s3 / rho2 * f[0]
                + a2 * c3 / rho2 * f[1];
            [u1, u2]
        };
        let mut w = [0.0; 2];
        assert!(p.input_to_form(&x, &[f[0], 0.0], &mut w));
        let printed = summary([f[0], 0.0]);
        for i in 0..2 {
            assert!((printed[i] - w[i]).abs() < 1e-10 * (1.0 + w[i].abs()), "q3'^2 and Fx terms of u{}", i + 1);
        }
        assert!(p.input_to_form(&x, &[0.0, f[1]], &mut w));
        let printed = summary([0.0, f[1]]);
        if (printed[0] - w[0]).abs() > 1e-6 && (printed[1] - w[1]).abs() > 1e-6 {
            fy_mismatch += 1;
        }
    }
    assert!(fy_mismatch > 90, "printed Fy terms agree in {} of 100", 100 - fy_mismatch);
}

/// E001-6: Remark 4's sufficient condition does not imply x* in D for lambda < 1;
/// the listing of u^4 uses targets (6/l^2, -3/l) whose x* is not in D.
#[test]
fn remark_4_and_the_listed_u4_targets() {
    let l = 0.5;
    let cert = Certificate::new(l);
    let x = [21.0 / (l * l), -6.0 / l, 0.0, 0.0, 1.0, 0.3];
    let condition = 6.0 * l * x[5].abs() / x[4].abs()
        + 5.0 * l * l * x[2].abs() / x[4].powf(2.0 / 3.0)
        + 2.0 * l.powi(3) * x[3].abs() / x[4].powf(2.0 / 3.0);
    assert!(condition < 1.0);
    assert!(!cert.classify(&x).in_d, "Remark 4 claims x* in D");
    for l in [0.5, 1.0, 2.0] {
        let cert = Certificate::new(l);
        for s in [1.0f64, -1.0, 2.0] {
            let text = [21.0 * s / (l * l), -6.0 * s / l, 0.0, 0.0, s.powi(3), 0.0];
            let listed = [6.0 * s / (l * l), -3.0 * s / l, 0.0, 0.0, s.powi(3), 0.0];
            assert!(cert.classify(&text).in_d);
            assert!(!cert.classify(&listed).in_d);
        }
    }
}

/// E001-9: (28) prints phi = y1^(1/n); with it h = x1 = y1 is decoupled from u2 at
/// every order, while phi = y_l^(1/n) gives relative degree n.
#[test]
fn section_4_phi_must_depend_on_the_last_chain() {
    let plant = Chained { orders: vec![1, 1, 1] };
    let h = |x: &[Jet]| x[0];
    let x0 = [0.7, -0.4, 1.3];
    let printed = |x: &[Jet], u: &mut [Jet]| {
        u[0] = x[0].cbrt();
        u[1] = Jet::constant(0.0);
    };
    let corrected = |x: &[Jet], u: &mut [Jet]| {
        u[0] = x[2].cbrt();
        u[1] = Jet::constant(0.0);
    };
    for r in 1..=3 {
        assert_eq!(decoupling(&plant, &printed, 1, &h, &x0, r).unwrap().coefficient, 0.0);
    }
    let d = decoupling(&plant, &corrected, 1, &h, &x0, 3).unwrap();
    assert!(d.coefficient.abs() > 0.1);
    // by hand: y1' = y3^(1/3), y1'' = y3' / (3 y3^(2/3)) = y2 y3^(1/3)/(3 y3^(2/3)), so L_g2 L^2 h = 1/(3 x3^(1/3))
    assert!((d.coefficient - 1.0 / (3.0 * x0[2].cbrt())).abs() < 1e-14);
}
