//! The chained-form paper's section 4: the high-order controller (29) built by the
//! Lie-derivative engine, with no hand-derived formula.

use nrfl_controllers::linearizing::chained::ChainedLinearizing;
use nrfl_controllers::linearizing::high_order::HighOrderChained;
use nrfl_core::hurwitz::gains_all_at;
use nrfl_core::{Control, Mode};
use nrfl_models::Chained;
use nrfl_sim::{Outcome, SimConfig, SimProblem, simulate};
use nrfl_tests::{Rng, brunovsky_solution};

/// With r = (2, 2, 2) and phi = y3^(1/3), the engine-built (29) is the hand-derived (25).
#[test]
fn engine_built_29_equals_25_on_system_16() {
    let hand = ChainedLinearizing::all_poles_at(1.4).unwrap();
    let engine = HighOrderChained::new(Chained::second_order(), Some(3), gains_all_at(1.4, 6).unwrap()).unwrap();
    let mut r = Rng::new(31);
    for _ in 0..200 {
        let mut x = r.vec(&[3.0; 6]);
        x[4] = x[4].signum() * (0.3 + x[4].abs());
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        hand.control(0.0, &x, &Mode::default(), &mut a);
        engine.control(0.0, &x, &Mode::default(), &mut b);
        for i in 0..2 {
            // 7 jet passes vs a closed form with x5^{-10/3}: 1e-9 relative
            assert!((a[i] - b[i]).abs() < 1e-9 * (1.0 + a[i].abs()), "u{}: {} vs {}", i + 1, a[i], b[i]);
        }
    }
}

/// Beyond (16): r = (1, 1, 1, 1) (n = 4, phi = y4^(1/5)) and r = (1, 1, 1, 1, 1)
/// (n = 5, phi = y5^(1/5)). Along the simulated closed loop, the engine's z(t) = T(x(t))
/// equals the exact Brunovsky solution.
#[test]
fn closed_loop_of_29_is_linear_in_z_beyond_system_16() {
    for (orders, lambda) in [(vec![1, 1, 1, 1], 1.0), (vec![1, 1, 1, 1, 1], 1.5)] {
        let plant = Chained { orders: orders.clone() };
        let n = orders.iter().sum::<usize>();
        let c = HighOrderChained::new(plant.clone(), None, gains_all_at(lambda, n).unwrap()).unwrap();
        let mut r = Rng::new(32);
        // a start whose exact z-trajectory keeps phi (a component of z) away from zero
        // With y2..y_{l-1} = 0: z = [y1, s, 0, ..., 0], s = phi(x); y1 = -n s / lambda makes every
        // coefficient of e^{lambda t} z2(t) positive (the analogue of D), so phi never crosses zero.
        let q = c.root as i32;
        let s0 = 1.1f64;
        let mut x0: Vec<f64> = r.vec(&vec![0.01; n]);
        x0[0] += -(n as f64) * s0 / lambda;
        x0[n - 1] += s0.powi(q);
        let mut z0 = vec![0.0; n];
        nrfl_core::Coordinates::transform(&c, &x0, &mut z0);
        assert!((0..=400).all(|k| brunovsky_solution(&z0, lambda, k as f64 * 0.05)[1] > 0.0), "phi crosses zero");
        let cfg = SimConfig { t_end: 10.0, rtol: 1e-11, atol: 1e-14, output_dt: Some(0.5), ..Default::default() };
        let mut worst = 0.0f64;
        let mut z = vec![0.0; n];
        let s = simulate(&SimProblem { plant: &plant, controller: &c, x0: &x0, t0: 0.0 }, &cfg, &mut |rec| {
            nrfl_core::Coordinates::transform(&c, rec.x, &mut z);
            let zl = brunovsky_solution(&z0, lambda, rec.t);
            let err = (0..n).map(|i| (z[i] - zl[i]).powi(2)).sum::<f64>().sqrt();
            let norm = zl.iter().map(|v| v * v).sum::<f64>().sqrt();
            worst = worst.max(err / norm);
        })
        .unwrap();
        assert_eq!(s.outcome, Outcome::Horizon, "{orders:?}: {s:?}");
        assert!(worst < 1e-6, "{orders:?}: worst relative z error {worst:e}");
        assert!(s.final_norm < 0.05 * x0.iter().map(|v| v * v).sum::<f64>().sqrt());
    }
}

#[test]
fn phi_on_the_first_chain_is_refused() {
    // r = (2, 2, 2) with an even root is rejected; a valid odd root is accepted
    assert!(HighOrderChained::new(Chained::second_order(), Some(4), gains_all_at(1.0, 6).unwrap()).is_err());
    assert!(HighOrderChained::new(Chained::second_order(), Some(7), gains_all_at(1.0, 6).unwrap()).is_ok());
}
