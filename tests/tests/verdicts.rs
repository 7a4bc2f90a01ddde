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
    let f = StateSweep::new(plant, law.clone() as Arc<dyn Controller>, vec![0.0, 0.0, 0.0, 0.0, 1.0, 0.0], sim).unwrap();
    let m = 81u64;
    let mc = MonteCarlo::new(f, Space::new(Sampler::Grid, m * m).axis("x1", -20.0, 60.0).axis("x2", -20.0, 5.0)).unwrap().threads(2);
    let rows = mc.collect().unwrap();
    let cert = law.d_and_w().unwrap();
    let (mut in_w, mut w_converged, mut late, mut timed) = (0, 0, 0, 0);
    let mut min_gap = f64::INFINITY;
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
            // reached the surface while simulating, never after (26)'s zero of z3; for the
            // crossings of the first 10 s (transversal ones) within a fraction of a second
            // of it (the monitor stops at |z3|/|z| = 1e-4, just before the zero; near-tangent
            // late approaches fall below that ratio earlier)
            Verdict::Singular if r.t_final <= t => {
                assert!(t >= 10.0 || t - r.t_final < 0.25, "start {x0:?}: stopped at {} but z3(t) = 0 at {t}", r.t_final);
                timed += 1;
            }
            // stopped by the convergence monitor with the crossing still ahead: reported singular
            Verdict::Singular => assert!(t > r.t_final - 1e-9, "{x0:?}: {r:?}, crossing at {t}"),
            // converged although z3 crosses zero later: only where the crossing lies well
            // after the run converged (x within 1e-6 of its start; 5 s more of e^{-t}
            // decay), where the integrated state pins (26)'s leading coefficient a5
            // only to the integration tolerance: the boundary layer of W's lower edge
            Verdict::Converged => {
                assert!(t > r.t_final + 5.0, "{x0:?} converged at {} but z3(t) = 0 at {t}", r.t_final);
                min_gap = min_gap.min(t - r.t_final);
                late += 1;
            }
            other => panic!("{x0:?}: {other} ({r:?})"),
        }
    }
    // every start in W converges but those on W's upper (tangency) boundary, where
    // z3(t) touches zero and the run stops at the singular tolerance
    assert!(in_w > 200, "the slice crosses W: {in_w} starts in W");
    assert!(in_w - w_converged <= 3, "{w_converged} of {in_w} starts in W converge");
    assert!(timed > 1000, "most starts outside W reach the surface while simulated ({timed})");
    // the basin fraction agrees with W's to within the boundary starts
    let converged = rows.iter().filter(|r| r.verdict.is_success()).count();
    assert!(converged.abs_diff(in_w) <= 3 + late, "{converged} converged, {in_w} in W, {late} late crossings");
    assert!(late * 100 <= rows.len(), "late crossings are a boundary layer: {late} of {}", rows.len());
    eprintln!("in W {in_w}, converged in W {w_converged}, converged outside W (late crossing) {late} (>= {min_gap:.1} s after converging), of {}", rows.len());
}
