//! The library Monte Carlo engine (`nrfl_sim::montecarlo`) used as a Rust
//! program would: rows independent of threads, chunks and batching; shards
//! that merge into exactly the single run; resume after an interruption;
//! merges and resumes that refuse mixed, incomplete or torn files; the
//! static balance against its closed form.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use nrfl_controllers::linearizing::chained::ChainedLinearizing;
use nrfl_core::mechanics::MechanicsOf;
use nrfl_core::{Controller, Plant};
use nrfl_models::{Chained, FlexJoint2};
use nrfl_sim::montecarlo::{
    Case, CsvOptions, InitialGenerator, MonteCarlo, Space, StateSweep, StaticBalance, Verdict, merge, merge_expecting,
};
use nrfl_sim::{Sampler, SimConfig};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nrfl-mc-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The chained-form paper's (16) under (25) on a box across W's boundary: every outcome kind of a slice.
fn chained_sweep(sampler: Sampler, n: u64) -> MonteCarlo<StateSweep> {
    let plant: Arc<dyn Plant> = Arc::new(Chained::second_order());
    let law: Arc<dyn Controller> = Arc::new(ChainedLinearizing::all_poles_at(1.0).unwrap());
    let sim = SimConfig { t_end: 40.0, ..SimConfig::default() };
    let f = StateSweep::new(plant, law, vec![0.0, 0.0, 0.0, 0.0, 1.0, 0.0], sim).unwrap();
    MonteCarlo::new(f, Space::new(sampler, n).seed(3).axis("x1", -20.0, 60.0).axis("x2", -20.0, 5.0)).unwrap()
}

fn debug_rows(mc: &MonteCarlo<StateSweep>) -> Vec<String> {
    // Debug prints f64 with round-trip digits: equal strings are equal bits
    mc.collect().unwrap().iter().map(|r| format!("{r:?}")).collect()
}

#[test]
fn rows_do_not_depend_on_threads_chunks_or_batching() {
    let reference = debug_rows(&chained_sweep(Sampler::Sobol, 300).threads(1).batched(false));
    let verdicts: std::collections::BTreeSet<String> =
        reference.iter().map(|r| r.split("verdict: ").nth(1).unwrap().split(',').next().unwrap().to_string()).collect();
    assert!(verdicts.len() >= 2, "the box must cross W's boundary: {verdicts:?}");
    for (threads, chunk, batched) in [(2, 2048, true), (3, 7, true), (2, 64, false), (1, 1, true)] {
        let rows = debug_rows(&chained_sweep(Sampler::Sobol, 300).threads(threads).chunk(chunk).batched(batched));
        assert_eq!(rows, reference, "threads {threads}, chunk {chunk}, batched {batched}");
    }
}

fn sidecar(p: &Path) -> PathBuf {
    p.with_extension("id")
}

fn opts(shard: Option<(u64, u64)>, resume: bool, id: &str, p: &Path) -> CsvOptions {
    CsvOptions { shard, resume, force: !resume, sidecar: Some((sidecar(p), id.to_string())) }
}

#[test]
fn shards_merge_into_the_single_run_and_resume_completes_a_torn_file() {
    let d = tmp("shards");
    let mc = chained_sweep(Sampler::Uniform, 500).chunk(64);
    let whole = d.join("whole.csv");
    let s = mc.to_csv(&whole, &opts(None, false, "A", &whole)).unwrap();
    assert_eq!(s.n, 500);
    assert_eq!(s.converged() + s.outcomes.iter().filter(|(k, _)| *k != "converged").map(|(_, v)| v).sum::<u64>(), 500);
    let shards: Vec<PathBuf> = (1..=3).map(|k| d.join(format!("s{k}.csv"))).collect();
    for (k, p) in shards.iter().enumerate() {
        mc.to_csv(p, &opts(Some((k as u64 + 1, 3)), false, "A", p)).unwrap();
    }
    // shard 2 torn in the middle of a row, as by kill -9, then resumed
    let bytes = std::fs::read(&shards[1]).unwrap();
    std::fs::write(&shards[1], &bytes[..bytes.len() / 2 + 3]).unwrap();
    mc.to_csv(&shards[1], &opts(Some((2, 3)), true, "A", &shards[1])).unwrap();
    assert_eq!(std::fs::read(&shards[1]).unwrap(), bytes, "resume completes the file to the uninterrupted bytes");
    let merged = d.join("merged.csv");
    assert_eq!(merge(&shards, &merged, sidecar, false).unwrap(), 500);
    assert_eq!(std::fs::read(&merged).unwrap(), std::fs::read(&whole).unwrap());
    // an existing output is not overwritten without force
    assert!(merge(&shards, &merged, sidecar, false).unwrap_err().to_string().contains("exists"));
    assert!(mc.to_csv(&whole, &CsvOptions::default()).unwrap_err().to_string().contains("exists"));
}

#[test]
fn merge_and_resume_refuse_what_would_mix_or_lose_rows() {
    let d = tmp("refuse");
    let mc = chained_sweep(Sampler::Uniform, 90).chunk(16);
    let shards: Vec<PathBuf> = (1..=3).map(|k| d.join(format!("s{k}.csv"))).collect();
    for (k, p) in shards.iter().enumerate() {
        mc.to_csv(p, &opts(Some((k as u64 + 1, 3)), false, "A", p)).unwrap();
    }
    let out = d.join("m.csv");
    let err = |e: nrfl_sim::montecarlo::SweepError| e.to_string();
    // a missing shard: a gap
    let m = err(merge(&[shards[0].clone(), shards[2].clone()], &out, sidecar, true).unwrap_err());
    assert!(m.contains("missing"), "{m}");
    // the last shard left out: no gap in the rows, only the total tells
    assert_eq!(merge(&shards[..2], &out, sidecar, true).unwrap(), 60);
    let m = err(merge_expecting(&shards[..2], &out, sidecar, true, Some(90)).unwrap_err());
    assert!(m.contains("samples 60..90 are missing"), "{m}");
    assert_eq!(merge_expecting(&shards, &out, sidecar, true, Some(90)).unwrap(), 90);
    std::fs::remove_file(&out).unwrap();
    // a shard twice
    let m = err(merge(&[shards[0].clone(), shards[0].clone(), shards[1].clone(), shards[2].clone()], &out, sidecar, true).unwrap_err());
    assert!(m.contains("twice"), "{m}");
    // a shard of another sweep (its identifying sidecar differs)
    std::fs::write(sidecar(&shards[2]), "B").unwrap();
    let m = err(merge(&shards, &out, sidecar, true).unwrap_err());
    assert!(m.contains("different sweep"), "{m}");
    std::fs::write(sidecar(&shards[2]), "A").unwrap();
    // a torn last line
    let bytes = std::fs::read(&shards[2]).unwrap();
    std::fs::write(&shards[2], &bytes[..bytes.len() - 5]).unwrap();
    let m = err(merge(&shards, &out, sidecar, true).unwrap_err());
    assert!(m.contains("truncated"), "{m}");
    assert!(!out.exists(), "a refused merge writes nothing");
    // the output may not be an input
    let m = err(merge(&shards, &shards[0], sidecar, true).unwrap_err());
    assert!(m.contains("also an input"), "{m}");
    // resume with another sweep's identity, or with the identity deleted
    let m = err(mc.to_csv(&shards[2], &opts(Some((3, 3)), true, "B", &shards[2])).unwrap_err());
    assert!(m.contains("differs"), "{m}");
    std::fs::remove_file(sidecar(&shards[2])).unwrap();
    let m = err(mc.to_csv(&shards[2], &opts(Some((3, 3)), true, "A", &shards[2])).unwrap_err());
    assert!(m.contains("missing"), "{m}");
    assert_eq!(std::fs::read(&shards[2]).unwrap(), &bytes[..bytes.len() - 5], "a refused resume changes nothing");
}

/// A parameter sweep from a closure: each sample builds its own controller
/// (the gain varies), so nothing is batched; rows still come in index order.
#[test]
fn a_closure_factory_sweeps_controller_parameters() {
    let plant: Arc<dyn Plant> = Arc::new(Chained::second_order());
    let factory = move |v: &[f64]| -> Result<Case, String> {
        let law = ChainedLinearizing::all_poles_at(v[0]).map_err(|e| e.to_string())?;
        Ok(Case {
            plant: plant.clone(),
            controller: Arc::new(law),
            x0: vec![48.5, -8.4375, 0.0, 0.0, 1.0, 0.0],
            sim: SimConfig { t_end: 60.0, ..SimConfig::default() },
        })
    };
    let mc = MonteCarlo::new(factory, Space::new(Sampler::Grid, 5).axis("lambda", 0.0, 2.0)).unwrap();
    let rows = mc.collect().unwrap();
    assert_eq!(rows.iter().map(|r| r.index).collect::<Vec<_>>(), [0, 1, 2, 3, 4]);
    // lambda = 0 is refused by the controller: the sample is invalid, the sweep goes on
    assert_eq!(rows[0].verdict, Verdict::Invalid);
    assert!(rows[1..].iter().all(|r| r.verdict != Verdict::Invalid), "{rows:?}");
    // the certificate columns come from the first sample that builds (sample 0 does not)
    assert_eq!(mc.set_names(), ["D", "W"]);
    // this start (in W for lambda = 1, from the slice of chained-slice.toml) converges
    // exactly for the gains whose W contains it: the simulation agrees with (26)
    assert!(rows[1..].iter().all(|r| r.verdict.is_success() == r.certified[1]), "{rows:?}");
    assert!(rows[1..].iter().any(|r| r.verdict.is_success()) && rows[1..].iter().any(|r| !r.verdict.is_success()), "{rows:?}");
}

/// A family of models (the backstepping robot with k2 and the start varied, a
/// controller per sample): the threads share each chunk's samples through one
/// queue (`nrfl_sim::batch::simulate_shared`), and the rows are still those of
/// one sample at a time, for any thread count and chunk size; an invalid sample
/// (k2 < 0 is refused) keeps its place.
#[test]
fn a_family_sweep_shared_by_threads_keeps_the_rows_of_single_runs() {
    use nrfl_controllers::backstepping::flexjoint2::FlexJoint2Backstepping;
    let factory = |v: &[f64]| -> Result<Case, String> {
        let robot = FlexJoint2 { k2: v[0], ..FlexJoint2::default() };
        robot.validate().map_err(|e| e.to_string())?;
        let law = FlexJoint2Backstepping::new(&robot, [4.0; 8]).map_err(|e| e.to_string())?;
        let x0 = vec![0.0, v[1], 0.0, std::f64::consts::FRAC_PI_8, 0.0, 0.0, 0.0, 0.0];
        Ok(Case {
            plant: Arc::new(robot),
            controller: Arc::new(law),
            x0,
            sim: SimConfig { t_end: 2.0, domain_limit: 1e3, ..SimConfig::default() },
        })
    };
    let sweep =
        || MonteCarlo::new(factory, Space::new(Sampler::Sobol, 90).seed(5).axis("k2", -20.0, 400.0).axis("q1_2", -1.5, 1.5)).unwrap();
    let rows = |mc: MonteCarlo<_>| mc.collect().unwrap().iter().map(|r| format!("{r:?}")).collect::<Vec<_>>();
    let reference = rows(sweep().threads(1).batched(false));
    assert!(reference.iter().any(|r| r.contains("Invalid")) && reference.iter().any(|r| !r.contains("Invalid")), "{reference:?}");
    for (threads, chunk) in [(1, 2048), (2, 2048), (2, 16), (3, 7)] {
        assert_eq!(rows(sweep().threads(threads).chunk(chunk)), reference, "threads {threads}, chunk {chunk}");
    }
}

/// Static balance on the backstepping paper's robot: by Newton on $N_{unact}(q, 0) = 0$ it
/// must reproduce the closed form $q_2 = q_1 + K_e^{-1}G_1(q_1)$ with
/// $G_1 = (0, p_7\cos q_{1,2})$, and leave the links with zero acceleration
/// under the motor torque that holds the motors.
#[test]
fn static_balance_matches_the_closed_form() {
    let p = FlexJoint2::default();
    for (a, b) in [(0.3, -0.7), (-1.2, 1.4), (0.0, 0.0), (2.5, -2.9)] {
        let mut x = vec![a, b, 0.0, 0.0, 0.1, -0.2, 0.3, 0.4];
        StaticBalance.complete(&p, &mut x).unwrap();
        assert_eq!((x[0], x[1]), (a, b), "links stay");
        assert_eq!(&x[4..], &[0.1, -0.2, 0.3, 0.4], "velocities stay");
        // 1e-14: one Newton step on rows linear in q2, a few roundings of k and p7 cos
        assert!((x[2] - a).abs() < 1e-14, "{x:?}");
        assert!((x[3] - (b + p.p7 * b.cos() / p.k2)).abs() < 1e-14, "{x:?}");
        let mut n = vec![0.0; 4];
        MechanicsOf::<f64>::bias(&p, &x[..4], &[0.0; 4], &mut n);
        assert!(n[0].abs() < 1e-12 && n[1].abs() < 1e-12, "link rows at rest: {n:?}");
    }
    // a plant that is not mechanical is refused with a reason
    assert!(StaticBalance.complete(&Chained::second_order(), &mut [0.0; 6]).unwrap_err().contains("mechanical"));
}

/// The cancel flag (Ctrl-C in the Python binding) stops a sweep at a chunk
/// boundary: the rows delivered are a prefix of the full run, the file keeps
/// its finished chunks, and resume completes it to the uninterrupted file.
#[test]
fn a_cancelled_sweep_stops_at_a_chunk_and_resumes_to_the_full_file() {
    use nrfl_sim::montecarlo::SweepError;
    use std::sync::atomic::{AtomicBool, Ordering};
    let d = tmp("cancel");
    let full = d.join("full.csv");
    chained_sweep(Sampler::Uniform, 300).chunk(32).to_csv(&full, &opts(None, false, "a", &full)).unwrap();
    let flag = Arc::new(AtomicBool::new(false));
    let f2 = flag.clone();
    let mc = chained_sweep(Sampler::Uniform, 300).chunk(32).cancel_on(flag.clone()).on_progress(move |k| {
        if k >= 64 {
            f2.store(true, Ordering::Relaxed);
        }
    });
    let part = d.join("part.csv");
    let err = mc.to_csv(&part, &opts(None, false, "a", &part)).unwrap_err();
    assert!(matches!(err, SweepError::Interrupted), "{err}");
    let rows = std::fs::read_to_string(&part).unwrap().lines().count() - 1;
    assert!((64..300).contains(&rows) && rows.is_multiple_of(32), "{rows} rows");
    let mut seen = 0;
    let err = mc.for_each(0..300, |_| -> Result<(), SweepError> {
        seen += 1;
        Ok(())
    });
    assert!(matches!(err, Err(SweepError::Interrupted)) && seen == 0, "a set flag stops before the first row");
    flag.store(false, Ordering::Relaxed);
    let resumed = chained_sweep(Sampler::Uniform, 300).chunk(32);
    resumed.to_csv(&part, &opts(None, true, "a", &part)).unwrap();
    assert_eq!(std::fs::read(&part).unwrap(), std::fs::read(&full).unwrap());
}
