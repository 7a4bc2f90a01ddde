//! `nrfl tune`: each grid point's counts against a plain sweep of the same
//! scenario at that point (the sweep summary's own outcome counts), the ranking,
//! the budget, and bad input refused with the key named.

use std::path::{Path, PathBuf};

use nrfl_cli::scenario;
use nrfl_cli::sweep::{RunControl, Sweep};
use nrfl_cli::tune::{self, Axis};

fn scenario_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios").join(name)
}

/// The backstepping paper's robot under uniform gains c: k2 and q1_2 varied, 8 starts.
fn points(budget: f64) -> Vec<tune::Point> {
    let axes = [tune::parse_axis("controller.c=1,4").unwrap()];
    tune::tune(&scenario_path("flexjoint2-stiffness.toml"), &[], &axes, Some(8), budget, Some(2)).unwrap()
}

#[test]
fn every_point_counts_what_its_own_sweep_counts_and_the_best_comes_first() {
    let pts = points(f64::INFINITY);
    assert_eq!(pts.len(), 2);
    for p in &pts {
        assert!(p.refused.is_none(), "{p:?}");
        let sets: Vec<String> = p.assignment.iter().map(|(k, v)| format!("{k}={v}")).chain(["sweep.n=8".to_string()]).collect();
        let t = scenario::load_table(&scenario_path("flexjoint2-stiffness.toml"), &sets).unwrap();
        let sw = Sweep::new(t, "flexjoint2-stiffness").unwrap().configure(&RunControl { threads: Some(1), ..Default::default() }).unwrap();
        let (rows, summary) = sw.rows(None).unwrap();
        assert_eq!(p.n, rows.len() as u64);
        assert_eq!(p.converged, summary.outcomes.get("converged").copied().unwrap_or(0), "{p:?} vs {:?}", summary.outcomes);
        // no budget: every converged run counts
        assert_eq!(p.within_budget, p.converged);
        let peak = rows.iter().filter(|r| r.verdict.is_success()).map(|r| r.max_abs_input).fold(f64::NAN, f64::max);
        assert_eq!(p.max_peak.to_bits(), peak.to_bits(), "{p:?}");
    }
    assert!(pts[0].within_budget >= pts[1].within_budget, "{pts:?}");
    let report = tune::report(&pts, f64::INFINITY);
    let best = &pts[0].assignment[0];
    assert!(report.contains(&format!("  {} = {}", best.0, best.1.as_toml())), "{report}");
}

#[test]
fn a_tighter_budget_never_counts_more_starts() {
    let free = points(f64::INFINITY);
    // the smallest peak of the converged runs: below it nothing is within budget
    let tight = points(free.iter().map(|p| p.median_peak).fold(f64::INFINITY, f64::min));
    for p in &free {
        let q = tight.iter().find(|q| q.assignment == p.assignment).unwrap();
        assert!(q.within_budget <= p.within_budget && q.converged == p.converged, "{p:?} {q:?}");
    }
    assert!(tight.iter().any(|q| q.within_budget < q.converged), "{tight:?}");
}

#[test]
fn bad_grids_are_refused_naming_the_key() {
    for (arg, needle) in [
        ("omega=1,2", "dotted"),
        ("controller.c", "KEY=v1"),
        ("controller.c=1,x y", "`x y` is neither a number nor a word"),
        ("controller.c=1,[2]", "neither a number nor a word"),
        ("controller.c=1,NaN", "not finite"),
    ] {
        let e = tune::parse_axis(arg).unwrap_err().to_string();
        assert!(e.contains(needle), "{arg}: {e}");
    }
    let file = scenario_path("flexjoint2-stiffness.toml");
    let run = |axes: &[Axis]| tune::tune(&file, &[], axes, Some(2), f64::INFINITY, Some(1)).unwrap_err().to_string();
    // a key the sweep varies (k2, by its bare name) would be overwritten sample by sample
    let e = run(&[tune::parse_axis("plant.k2=1,2").unwrap()]);
    assert!(e.contains("plant.k2") && e.contains("sweep.vary"), "{e}");
    // a typo refuses every point: one error naming it
    let e = run(&[tune::parse_axis("controller.cc=1,2").unwrap()]);
    assert!(e.contains("cc"), "{e}");
    let one = |x: f64| Axis { key: "controller.c".into(), values: vec![tune::Value::Number(x)] };
    let e = run(&[one(1.0), one(2.0)]);
    assert!(e.contains("twice"), "{e}");
    assert!(tune::tune(&file, &[], &[tune::parse_axis("controller.c=4").unwrap()], Some(2), -1.0, Some(1)).is_err());
}

/// A grid of words: the two automatic designs of the generic linearizing controller
/// on the backstepping paper's robot (`flexjoint2-box.toml`, 8 starts). Each point
/// counts what a plain sweep with that word set counts, and the best point is
/// printed as a quoted TOML string.
#[test]
fn a_grid_of_words_compares_designs() {
    let file = scenario_path("flexjoint2-box.toml");
    let axes = [tune::parse_axis("controller.design=spectrum,lqr").unwrap()];
    assert_eq!(axes[0].values, [tune::Value::Word("spectrum".into()), tune::Value::Word("lqr".into())]);
    let pts = tune::tune(&file, &[], &axes, Some(8), 1000.0, Some(2)).unwrap();
    assert_eq!(pts.len(), 2);
    for p in &pts {
        assert!(p.refused.is_none(), "{p:?}");
        let sets = [format!("controller.design={}", p.assignment[0].1.as_toml()), "sweep.n=8".to_string()];
        let t = scenario::load_table(&file, &sets).unwrap();
        let sw = Sweep::new(t, "flexjoint2-box").unwrap().configure(&RunControl { threads: Some(1), ..Default::default() }).unwrap();
        let (rows, summary) = sw.rows(None).unwrap();
        assert_eq!(p.n, rows.len() as u64);
        assert_eq!(p.converged, summary.outcomes.get("converged").copied().unwrap_or(0), "{p:?} vs {:?}", summary.outcomes);
    }
    let report = tune::report(&pts, 1000.0);
    assert!(report.contains(&format!("  controller.design = \"{}\"", pts[0].assignment[0].1)), "{report}");
}
