//! The chained-form paper's section 3: every transcribed formula checked by a second route.

use nrfl_controllers::certificates::chained::{Certificate, printed_d_inequalities};
use nrfl_controllers::linearizing::chained::{
    ChainedLinearizing, feedback_25_as_printed, inputs_from_z, inverse_transform, transform, v_terms,
};
use nrfl_core::lie::{closed_loop_lie_derivatives, decoupling};
use nrfl_core::{Control, Jet, Mode, Scalar};
use nrfl_models::Chained;
use nrfl_sim::{Outcome, SimConfig, SimProblem, simulate};
use nrfl_tests::{Rng, brunovsky_solution};

fn random_states(n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut r = Rng::new(seed);
    (0..n)
        .map(|_| {
            let mut x = r.vec(&[3.0, 3.0, 3.0, 3.0, 3.0, 3.0]);
            // keep away from the singular surface x5 = 0, both signs
            x[4] = x[4].signum() * (0.2 + x[4].abs());
            x
        })
        .collect()
}

/// Relative agreement; the scale floor 1 avoids dividing by values near zero.
fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn inverse_21_inverts_18_both_ways() {
    for x in random_states(1000, 1) {
        let z = transform(&x);
        let xb = inverse_transform(&z);
        let zb = transform(&xb);
        for i in 0..6 {
            // T involves x5^{-8/3} with |x5| >= 0.2 (factor ~70): 1e-11 covers the rounding
            assert!(close(xb[i], x[i], 1e-11), "x[{i}]: {} vs {}", xb[i], x[i]);
            assert!(close(zb[i], z[i], 1e-11), "z[{i}]");
        }
    }
}

/// The Lie-derivative engine along $f_0 = f + g_1 x_5^{1/3}$ gives $L^k h$, $k \le 5$,
/// equal to (18); $L^6 h$ and $L_{g_2} L^5 h$ equal the two parts of (19) (corrected).
#[test]
fn lie_engine_reproduces_18_and_19() {
    let plant = Chained::second_order();
    let feedback = |x: &[Jet], u: &mut [Jet]| {
        u[0] = x[4].cbrt();
        u[1] = Jet::constant(0.0);
    };
    let h = |x: &[Jet]| x[0];
    for x in random_states(200, 2) {
        let d = decoupling(&plant, &feedback, 1, &h, &x, 6).unwrap();
        let z = transform(&x);
        let (alpha, beta) = v_terms(&x);
        for k in 0..6 {
            // both sides are a few dozen flops on O(10^2) magnitudes
            assert!(close(d.derivatives[k], z[k], 1e-10), "L^{k} h: {} vs (18) {}", d.derivatives[k], z[k]);
        }
        assert!(close(d.derivatives[6], alpha, 1e-9), "L^6 h: {} vs (19) {}", d.derivatives[6], alpha);
        assert!(close(d.coefficient, beta, 1e-10), "L_g2 L^5 h: {} vs {}", d.coefficient, beta);
    }
}

/// (19) as printed has $x_5^3$ where $x_5^{7/3}$ belongs: the engine disagrees with it.
#[test]
fn printed_19_second_term_is_wrong() {
    let plant = Chained::second_order();
    let feedback = |x: &[Jet], u: &mut [Jet]| {
        u[0] = x[4].cbrt();
        u[1] = Jet::constant(0.0);
    };
    let x = [0.0, 0.0, 1.0, 0.0, 8.0, 1.0];
    let l = closed_loop_lie_derivatives(&plant, &feedback, &|x: &[Jet]| x[0], &x, 6).unwrap();
    let (x3, x4, x5, x6) = (x[2], x[3], x[4], x[5]);
    let printed = -5.0 / 9.0 * x3 * x3 / x5 + 50.0 / 27.0 * x3 * x6 * x6 / x5.powi(3)
        - 2.0 / 3.0 * x4 * x6 / x5.powf(4.0 / 3.0)
        - 80.0 / 81.0 * x6.powi(4) / x5.powf(11.0 / 3.0);
    assert!((l[6] - printed).abs() > 1e-3, "printed (19) would agree");
    assert!(close(l[6], v_terms(&x).0, 1e-12));
}

/// (25) as printed equals $u_2 = (v - \alpha)/\beta$ with $v = -Kz$, $z$ from (18).
#[test]
fn printed_25_equals_19_with_v_minus_kz() {
    for lambda in [0.5, 1.0, 2.3] {
        let law = ChainedLinearizing::all_poles_at(lambda).unwrap();
        for x in random_states(300, 3) {
            let mut u = [0.0; 2];
            law.control(0.0, &x, &Mode::default(), &mut u);
            let printed = feedback_25_as_printed(&x, &law.gains);
            assert!(close(u[0], printed[0], 1e-14));
            // 13 terms up to ~1e4 in size near |x5| = 0.2: 1e-10 relative to the largest
            assert!(close(u[1], printed[1], 1e-10), "λ={lambda} x={x:?}: {} vs {}", u[1], printed[1]);
        }
    }
}

/// (22) corrected ($15 z_5^2$): the inputs from $(z, v)$ equal the feedback built
/// from (19); the printed $45 z_5^2$ does not.
#[test]
fn inputs_22_match_the_feedback() {
    let law = ChainedLinearizing::all_poles_at(1.0).unwrap();
    for x in random_states(300, 4) {
        let z = transform(&x);
        let v = law.v(&z);
        let from_z = inputs_from_z(&z, v);
        let mut u = [0.0; 2];
        law.control(0.0, &x, &Mode::default(), &mut u);
        assert!(close(from_z[0], u[0], 1e-13));
        assert!(close(from_z[1], u[1], 1e-9), "{} vs {}", from_z[1], u[1]);
    }
    let z = [0.0, 0.0, 1.0, 0.0, 1.0, 0.0];
    let printed_u2 = 3.0 * z[2] * 0.0 + 18.0 * z[3] * z[5] + 45.0 * z[4] * z[4];
    let x = inverse_transform(&z);
    let (alpha, beta) = v_terms(&x);
    assert!(close((0.0 - alpha) / beta, 15.0, 1e-13));
    assert!((printed_u2 - 15.0f64).abs() > 1.0);
}

/// The a_i of (26) as printed equal the generic construction, and $z_3(t)$ of the
/// exact linear solution equals $e^{-\lambda t}\sum a_i t^{i-1}$.
#[test]
fn coefficients_26_match_the_linear_solution() {
    let mut r = Rng::new(5);
    for &l in &[0.5, 1.0, 1.7] {
        let cert = Certificate::new(l);
        for _ in 0..200 {
            let z: [f64; 6] = r.vec(&[2.0; 6]).try_into().unwrap();
            let a = cert.a_coefficients(&z);
            let printed = [
                z[2],
                l * z[2] + z[3],
                0.5 * (l * l * z[2] + 2.0 * l * z[3] + z[4]),
                (l.powi(3) * z[2] + 3.0 * l * l * z[3] + 3.0 * l * z[4] + z[5]) / 6.0,
                -(l.powi(6) * z[0]
                    + 6.0 * l.powi(5) * z[1]
                    + 14.0 * l.powi(4) * z[2]
                    + 16.0 * l.powi(3) * z[3]
                    + 9.0 * l * l * z[4]
                    + 2.0 * l * z[5])
                    / 24.0,
                (l.powi(7) * z[0]
                    + 5.0 * l.powi(6) * z[1]
                    + 10.0 * l.powi(5) * z[2]
                    + 10.0 * l.powi(4) * z[3]
                    + 5.0 * l.powi(3) * z[4]
                    + l * l * z[5])
                    / 120.0,
            ];
            for i in 0..6 {
                assert!(close(a[i], printed[i], 1e-12), "a_{}", i + 1);
            }
            for &t in &[0.3, 2.0, 7.5] {
                let z3 = brunovsky_solution(&z, l, t)[2];
                let p: f64 = a.iter().rev().fold(0.0, |acc, c| acc * t + c);
                assert!(close(z3, (-l * t).exp() * p, 1e-11), "z3({t})");
            }
        }
    }
}

/// D as printed vs D from the a_i: printed inequalities 2, 4, 5 agree on every
/// sample; 1 and 3 (misprints E001-5) disagree on some.
#[test]
fn printed_d_inequalities_against_the_definition() {
    let cert = Certificate::new(1.0);
    let mut disagree = [0usize; 5];
    let mut r = Rng::new(6);
    for _ in 0..20000 {
        let mut x = r.vec(&[10.0, 5.0, 3.0, 3.0, 3.0, 3.0]);
        x[4] = x[4].signum() * (0.05 + x[4].abs());
        let m = cert.classify(&x);
        let p = printed_d_inequalities(&x, 1.0);
        // printed order is i = 2, 3, 4, 6, 5
        let by_def = [m.z3_a[1] > 0.0, m.z3_a[2] > 0.0, m.z3_a[3] > 0.0, m.z3_a[5] > 0.0, m.z3_a[4] > 0.0];
        for k in 0..5 {
            if p[k] != by_def[k] {
                disagree[k] += 1;
            }
        }
    }
    assert_eq!([disagree[1], disagree[3], disagree[4]], [0, 0, 0], "{disagree:?}");
    assert!(disagree[0] > 0 && disagree[2] > 0, "{disagree:?}");
}

/// Every sampled state in D is in W (Descartes), and W is decided consistently
/// with the exact z3(t) on a fine grid.
#[test]
fn d_is_inside_w_and_w_matches_the_exact_z3() {
    let cert = Certificate::new(1.0);
    let mut r = Rng::new(7);
    let (mut n_d, mut n_w, mut n_not_w) = (0, 0, 0);
    for i in 0..5000 {
        let mut x = r.vec(&[10.0, 5.0, 3.0, 3.0, 3.0, 3.0]);
        x[4] = x[4].signum() * (0.05 + x[4].abs());
        if i % 2 == 0 {
            // half the samples near Remark 4's x* = [21 s, -6 s, 0, 0, s^3, 0], where D is not thin
            let sc = x[4].cbrt();
            let d = r.vec(&[2.0, 0.5, 0.1, 0.1, 0.0, 0.1]);
            x = vec![21.0 * sc + d[0], -6.0 * sc + d[1], d[2], d[3], x[4], d[5]];
        }
        let m = cert.classify(&x);
        if m.in_d {
            n_d += 1;
            assert!(m.in_w);
        }
        let z = transform(&x);
        // grid scan of the exact solution: a sign change proves "not in W"
        let mut crossed = false;
        let mut prev = z[2];
        for k in 1..=4000 {
            let t = k as f64 * 0.01;
            let z3 = brunovsky_solution(&z, 1.0, t)[2];
            if z3.signum() != prev.signum() {
                crossed = true;
                break;
            }
            prev = z3;
        }
        if crossed {
            assert!(!m.in_w, "grid crossing but classified in W: {x:?}");
            n_not_w += 1;
        } else if m.in_w {
            n_w += 1;
        }
    }
    assert!(n_d > 20 && n_w > n_d && n_not_w > 100, "{n_d} {n_w} {n_not_w}");
    eprintln!("D: {n_d}, W (not D): {n_w}, outside W: {n_not_w}");
}

fn run_25(x0: &[f64], lambda: f64, cfg: &SimConfig, record: &mut Vec<(f64, Vec<f64>)>) -> nrfl_sim::RunSummary {
    let plant = Chained::second_order();
    let law = ChainedLinearizing::all_poles_at(lambda).unwrap();
    let problem = SimProblem { plant: &plant, controller: &law, x0, t0: 0.0 };
    simulate(&problem, cfg, &mut |r| record.push((r.t, r.x.to_vec()))).unwrap()
}

/// From a state in D, the x-space closed loop under (25) equals the exact linear
/// z-space solution mapped back through (21), to 1e-6 relative over [0, 20].
#[test]
fn closed_loop_in_x_matches_linear_z_solution() {
    let x0 = [5.5, -2.2, -2.2, 0.0, 1.0, 0.0]; // the benchmark's centre: in W
    let x_in_d = [21.0, -6.0, 0.01, 0.0, 1.0, 0.01]; // near Remark 4's x* (lambda = 1)
    let cert = Certificate::new(1.0);
    assert!(cert.classify(&x_in_d).in_d);
    assert!(cert.classify(&x0).in_w);
    for x0 in [x0, x_in_d] {
        let cfg = SimConfig { rtol: 1e-11, atol: 1e-16, output_dt: Some(0.25), ..Default::default() };
        let mut rec = Vec::new();
        let s = run_25(&x0, 1.0, &cfg, &mut rec);
        assert_eq!(s.outcome, Outcome::Horizon);
        let z0 = transform(&x0);
        let mut worst = 0.0f64;
        for (t, x) in &rec {
            let xr = inverse_transform(&brunovsky_solution(&z0, 1.0, *t));
            let err = (0..6).map(|i| (x[i] - xr[i]).powi(2)).sum::<f64>().sqrt();
            let norm = xr.iter().map(|v| v * v).sum::<f64>().sqrt();
            worst = worst.max(err / norm);
        }
        assert!(worst < 1e-6, "worst relative error {worst:e}");
        assert!(rec.last().unwrap().0 == 20.0);
    }
}

/// W against long simulations: from states in W, (25) runs to t = 40 without
/// reaching x5 = 0; from states outside W, the run stops at the singular
/// surface, close to the predicted first root of z3.
#[test]
fn w_agrees_with_long_simulations() {
    let cert = Certificate::new(1.0);
    let mut r = Rng::new(8);
    let (mut inside, mut outside) = (0, 0);
    // converge_tol: below ~1e-6 the components x5 ~ |x|^3 fall under atol and z3 = x5^{1/3}
    // is numerical noise, so a converged run is stopped before that.
    let cfg = SimConfig { t_end: 40.0, rtol: 1e-9, atol: 1e-12, converge_tol: Some(1e-6), ..Default::default() };
    while inside < 15 || outside < 15 {
        let mut x = r.vec(&[6.0, 3.0, 2.0, 2.0, 2.0, 2.0]);
        x[4] = x[4].signum() * (0.3 + x[4].abs());
        let m = cert.classify(&x);
        let s = run_25(&x, 1.0, &cfg, &mut Vec::new());
        if m.in_w && inside < 15 {
            inside += 1;
            assert_eq!(s.outcome, Outcome::Converged, "in W: {x:?} -> {s:?}");
        } else if !m.in_w && outside < 15 {
            outside += 1;
            let ts = m.singular_time.unwrap();
            if ts > 35.0 {
                outside -= 1;
                continue;
            }
            assert!(matches!(s.outcome, Outcome::Singular { .. }), "not in W: {x:?} -> {:?}", s.outcome);
            // stopped at |z3|/|z| = 1e-4 shortly before the root
            assert!(s.t_final <= ts + 1e-6 && s.t_final > ts - 0.5, "stopped at {} predicted {ts}", s.t_final);
        }
    }
}

#[test]
fn jets_and_f64_agree_on_the_feedback() {
    let law = ChainedLinearizing::all_poles_at(1.3).unwrap();
    for x in random_states(50, 9) {
        let xj: Vec<Jet> = x.iter().map(|&v| Jet::variable(v, 3)).collect();
        let mut uj = [Jet::constant(0.0); 2];
        law.control(0.0, &xj, &Mode::default(), &mut uj);
        let mut u = [0.0; 2];
        law.control(0.0, &x, &Mode::default(), &mut u);
        assert!(close(uj[0].re(), u[0], 1e-15) && close(uj[1].re(), u[1], 1e-12));
    }
}
