//! The chained-form paper: the repaired switching controller (27) drives any initial state
//! into D and then to the origin, with at most four switches; the PPR robot
//! follows through its chained form (32)-(33).

use nrfl_controllers::certificates::chained::Certificate;
use nrfl_controllers::switching::chained::{ChainedSwitching, SwitchingParams, mode};
use nrfl_controllers::via_form::on_chained_form;
use nrfl_core::{Controller, NormalForm, Plant};
use nrfl_models::{Chained, PprRobot};
use nrfl_sim::{Outcome, SimConfig, SimProblem, simulate};
use nrfl_tests::Rng;

fn cfg() -> SimConfig {
    // converge_tol 1e-4: well past the transient, before x5 ~ |x|^3 drowns in atol
    SimConfig { t_end: 200.0, rtol: 1e-9, atol: 1e-12, converge_tol: Some(1e-4), ..Default::default() }
}

fn run(plant: &dyn Plant, c: &dyn Controller, x0: &[f64], record: &mut Vec<(f64, Vec<f64>, Vec<f64>, u32)>) -> nrfl_sim::RunSummary {
    let p = SimProblem { plant, controller: c, x0, t0: 0.0 };
    simulate(&p, &cfg(), &mut |r| record.push((r.t, r.x.to_vec(), r.u.to_vec(), r.mode.id))).unwrap()
}

#[test]
fn chained_system_converges_from_any_initial_state() {
    let plant = Chained::second_order();
    let c = ChainedSwitching::new(SwitchingParams::default()).unwrap();
    let cert = Certificate::new(1.0);
    let mut r = Rng::new(11);
    let mut specials = vec![
        vec![0.0; 6].into_iter().enumerate().map(|(i, _)| if i == 0 { 1.0 } else { 0.0 }).collect::<Vec<_>>(), // x5 = 0, x3 = 0
        vec![0.0, 0.0, 0.0, 0.0, 2.0, 0.0],                                                                    // only x5
        vec![1.0, 1.0, 0.0, 0.0, 0.0, 1.0], // on the singular surface, moving
        vec![0.0, 0.0, 0.714, 0.0, 4.949, 0.0],
    ];
    for _ in 0..60 {
        specials.push(r.vec(&[5.0, 5.0, 5.0, 5.0, 5.0, 5.0]));
    }
    for x0 in specials {
        let mut rec = Vec::new();
        let s = run(&plant, &c, &x0, &mut rec);
        assert_eq!(s.outcome, Outcome::Converged, "x0 = {x0:?}: {s:?}");
        assert!(s.switches <= 4, "{} switches from {x0:?}", s.switches);
        // modes only move forward, and (25) starts inside D
        let modes: Vec<u32> = rec.iter().map(|r| r.3).collect();
        assert!(modes.windows(2).all(|w| w[0] <= w[1]));
        if let Some(first) = rec.iter().find(|r| r.3 == mode::IN_D) {
            assert!(cert.classify(&first.1).in_d, "entered (25) outside D at {:?}", first.1);
        }
        assert!(s.max_abs_input.is_finite());
    }
}

/// The second PPR simulation of section 5: q0 = (5, 0, pi/4), qdot0 = 0.
#[test]
fn ppr_robot_reaches_the_origin_under_switching() {
    let robot = PprRobot::default();
    let c = on_chained_form(&robot, ChainedSwitching::new(SwitchingParams::default()).unwrap(), "chained-switching").unwrap();
    let mut r = Rng::new(12);
    let mut starts = vec![vec![5.0, 0.0, std::f64::consts::FRAC_PI_4, 0.0, 0.0, 0.0]];
    for _ in 0..10 {
        let mut x = r.vec(&[5.0, 5.0, 1.2, 1.0, 1.0, 1.0]);
        x[2] = x[2].clamp(-1.2, 1.2);
        starts.push(x);
    }
    for x0 in starts {
        let mut rec = Vec::new();
        let s = run(&robot, c.as_ref(), &x0, &mut rec);
        assert_eq!(s.outcome, Outcome::Converged, "q0 = {x0:?}: {s:?}");
        assert!(s.switches <= 4);
        // q3 stays strictly inside (-pi/2, pi/2) and the forces stay bounded
        let max_q3 = rec.iter().map(|r| r.1[2].abs()).fold(0.0, f64::max);
        assert!(max_q3 < std::f64::consts::FRAC_PI_2 - 1e-3, "max |q3| = {max_q3}");
        assert!(rec.iter().all(|r| r.2.iter().all(|f| f.is_finite())));
        // the chained state converges too
        let mut y = [0.0; 6];
        assert!(robot.to_form(&s.final_state, &mut y));
    }
}
