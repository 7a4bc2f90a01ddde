//! Verdicts right by default, on seed 001's slice across W's boundary: the
//! chained system (16) under (25) with all poles at -1, x3 = x4 = x6 = 0,
//! x5 = 1, x1, x2 on a grid, and only `t_end = 40` set (every other run
//! setting at its default). The simulated verdict of each start is checked
//! against the exact analytic route: W and the first zero of z3(t) of (26).

use std::sync::Arc;

use nrfl_controllers::linearizing::chained::ChainedLinearizing;
use nrfl_core::{Certificate, Controller, Plant};
use nrfl_models::Chained;
use nrfl_sim::montecarlo::{MonteCarlo, Space, StateSweep, Verdict};
use nrfl_sim::{Sampler, SimConfig};

#[test]
fn the_slice_across_w_is_reported_as_w_predicts() {
    let law = Arc::new(ChainedLinearizing::all_poles_at(1.0).unwrap());
    let plant: Arc<dyn Plant> = Arc::new(Chained::second_order());
    let sim = SimConfig { t_end: 40.0, ..SimConfig::default() };
    let f = StateSweep::new(plant, law.clone() as Arc<dyn Controller>, vec![0.0, 0.0, 0.0, 0.0, 1.0, 0.0], sim.clone()).unwrap();
    let m = 81u64;
    let mc = MonteCarlo::new(f, Space::new(Sampler::Grid, m * m).axis("x1", -20.0, 60.0).axis("x2", -20.0, 5.0)).unwrap().threads(2);
    let rows = mc.collect().unwrap();
    let cert = law.d_and_w().unwrap();
    let (mut in_w, mut w_converged, mut late, mut timed) = (0, 0, 0, 0);
    for r in &rows {
        let x0 = [r.values[0], r.values[1], 0.0, 0.0, 1.0, 0.0];
        let mut inside = [false; 2];
        cert.contains(&x0, &mut inside);
        let crossing = cert.singular_time(&x0);
        assert_eq!(inside[1], crossing.is_none(), "W is exactly 'no zero of z3(t) ahead'");
        if inside[1] {
            in_w += 1;
            if r.verdict == Verdict::Converged {
                w_converged += 1;
            }
            continue;
        }
        let t = crossing.unwrap();
        match r.verdict {
            Verdict::Singular => {
                assert!(r.t_final <= t + 1e-9, "{x0:?}: stopped at {} after (26)'s zero of z3 at {t}", r.t_final);
                let d0 = x0.iter().map(|v| v * v).sum::<f64>().sqrt();
                if r.final_norm <= sim.converge_tol_for(d0) * (1.0 + 1e-9) {
                    // the convergence monitor stopped it with the crossing still ahead (up to
                    // ~10^3 s later, beyond what the integrated state resolves): reported
                    // singular from (26) at the start
                    late += 1;
                } else {
                    // reached the surface while simulating; for the crossings of the first
                    // 10 s (transversal ones) within a fraction of a second of (26)'s zero (the
                    // monitor stops at |z3|/|z| = 1e-4; near-tangent approaches fall below it earlier)
                    assert!(t >= 10.0 || t - r.t_final < 0.25, "start {x0:?}: stopped at {} but z3(t) = 0 at {t}", r.t_final);
                    timed += 1;
                }
            }
            other => panic!("{x0:?}: {other} ({r:?})"),
        }
    }
    // every start in W converges but those on W's upper (tangency) boundary, where
    // z3(t) touches zero and the run stops at the singular tolerance
    assert!(in_w > 200, "the slice crosses W: {in_w} starts in W");
    assert!(in_w - w_converged <= 3, "{w_converged} of {in_w} starts in W converge");
    assert!(timed > 1000, "most starts outside W reach the surface while simulated ({timed})");
    // no start whose z3(t) crosses zero is converged (the arms above), so the basin
    // fraction is W's but for the tangency starts
    let converged = rows.iter().filter(|r| r.verdict.is_success()).count();
    assert_eq!(converged, w_converged);
    assert!(late > 0, "the slice has starts whose crossing comes after the run converged numerically");
    eprintln!("in W {in_w}, converged {converged}, crossings certified ahead of a numerically converged run {late}, of {}", rows.len());
}
