//! Verdicts right by default, on the chained-form paper's slice across W's boundary: the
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

/// `sim.input_limit`: a run stops as `input_limit` at the first accepted step
/// whose input exceeds the limit, and is otherwise the unlimited run: the
/// recorded trajectory is a prefix of the unlimited one, and a limit above
/// the unlimited run's peak changes nothing, bit for bit. In a sweep (where
/// the limit turns batching off) each row is the scalar run's.
#[test]
fn an_input_limit_ends_the_run_as_its_own_outcome() {
    use nrfl_sim::{Outcome, SimProblem, simulate};
    let law = ChainedLinearizing::all_poles_at(1.0).unwrap();
    let plant = Chained::second_order();
    let x0 = [21.0, -6.0, 0.01, 0.0, 1.0, 0.01]; // the start in D of chained-in-d.toml
    let run = |limit: Option<f64>| {
        let cfg = SimConfig { t_end: 40.0, input_limit: limit, ..SimConfig::default() };
        let mut trace: Vec<(f64, Vec<f64>)> = Vec::new();
        let p = SimProblem { plant: &plant, controller: &law, x0: &x0, t0: 0.0 };
        let s = simulate(&p, &cfg, &mut |r| trace.push((r.t, r.x.to_vec()))).unwrap();
        (s, trace)
    };
    let (free, free_trace) = run(None);
    assert_eq!(free.outcome, Outcome::Converged);
    let peak = free.max_abs_input;
    let (above, above_trace) = run(Some(2.0 * peak));
    assert_eq!(
        (above.outcome.clone(), above.t_final, above.final_state.clone()),
        (free.outcome.clone(), free.t_final, free.final_state.clone())
    );
    assert_eq!(above_trace, free_trace);
    let (cut, cut_trace) = run(Some(0.5 * peak));
    assert_eq!(cut.outcome, Outcome::InputLimit);
    assert!(cut.max_abs_input > 0.5 * peak && cut.max_abs_input <= peak, "{} vs peak {peak}", cut.max_abs_input);
    assert!(cut.t_final < free.t_final);
    assert_eq!(cut_trace[..], free_trace[..cut_trace.len()], "the limited run is a prefix of the free one");
    assert_eq!(cut_trace.last().unwrap().0, cut.t_final);

    // in a sweep: the same verdicts as the scalar runs, on lanes or not
    let sim = SimConfig { t_end: 40.0, input_limit: Some(0.5 * peak), ..SimConfig::default() };
    let f =
        StateSweep::new(Arc::new(plant.clone()) as Arc<dyn Plant>, Arc::new(law.clone()) as Arc<dyn Controller>, x0.to_vec(), sim.clone())
            .unwrap();
    let mc = MonteCarlo::new(f, Space::new(Sampler::Grid, 9).axis("x1", 19.0, 23.0)).unwrap();
    let rows = mc.collect().unwrap();
    assert!(rows.iter().any(|r| r.verdict == Verdict::InputLimit), "the sweep meets the limit");
    for r in rows {
        let mut x = x0;
        x[0] = r.values[0];
        let p = SimProblem { plant: &plant, controller: &law, x0: &x, t0: 0.0 };
        let s = simulate(&p, &sim, &mut |_| {}).unwrap();
        assert_eq!((r.verdict, r.t_final), (Verdict::of(&s.outcome), s.t_final));
    }
}
