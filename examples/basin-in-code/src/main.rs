//! Mapping where a controller works, from Rust code alone: no scenario file,
//! no CLI, no direct rayon. Run with an output folder:
//!
//!     cargo run --release -p nrfl-example-basin-in-code -- /tmp/basin
//!
//! 1. the chained-form paper's chained system (16) under the linearizing controller (25):
//!    a Sobol sweep summarized in memory, the same sweep as two shards merged
//!    into exactly the single-run file, an interrupted shard resumed, and a
//!    refined 2-D grid near the basin boundary;
//! 2. the backstepping paper's flexible-joint robot under the generic triangulating
//!    backstepping, link angles swept with the motors at the static balance;
//! 3. a parameter sweep: the same robot's stiffness k2 and start varied, a robot
//!    and a controller built per sample by a closure (the samples' compiled laws
//!    share SIMD lanes as a family of models), batched and one at a time.

use std::error::Error;
use std::path::PathBuf;
use std::sync::Arc;

use nrfl_controllers::backstepping::flexjoint2::FlexJoint2Backstepping;
use nrfl_controllers::backstepping::triangular::TriangularBackstepping;
use nrfl_controllers::linearizing::chained::ChainedLinearizing;
use nrfl_models::{Chained, FlexJoint2};
use nrfl_sim::montecarlo::{Case, CsvOptions, MonteCarlo, Space, StateSweep, StaticBalance, merge};
use nrfl_sim::{Sampler, SimConfig};

fn main() -> Result<(), Box<dyn Error>> {
    let dir = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "basin-out".into()));
    std::fs::create_dir_all(&dir)?;

    // --- 1. the chained system (16) under (25), all poles at -1 -------------
    let plant = Arc::new(Chained::second_order());
    let law = Arc::new(ChainedLinearizing::all_poles_at(1.0)?);
    let sim = SimConfig { t_end: 40.0, ..SimConfig::default() };
    let start = vec![0.0, 0.0, 0.0, 0.0, 1.0, 0.0]; // x5 = 1, the rest varied or zero
    let sweep = |sampler, n| -> Result<_, Box<dyn Error>> {
        let factory = StateSweep::new(plant.clone(), law.clone(), start.clone(), sim.clone())?;
        let space = Space::new(sampler, n).seed(7).axis("x1", -20.0, 60.0).axis("x2", -20.0, 5.0);
        Ok(MonteCarlo::new(factory, space)?.threads(2))
    };

    let mc = sweep(Sampler::Sobol, 4096)?;
    let s = mc.summary()?;
    println!(
        "chained (25): {} samples, basin {:.4} [{:.4}, {:.4}], in W {}, counterexamples {}",
        s.n, s.basin_fraction, s.basin_wilson95.0, s.basin_wilson95.1, s.certified["in_w"], s.n_counterexamples
    );

    // the whole sweep to one file, and the same sweep as two shards, merged
    let whole = dir.join("whole.csv");
    mc.to_csv(&whole, &CsvOptions { force: true, ..Default::default() })?;
    let shards: Vec<PathBuf> = (1..=2).map(|k| dir.join(format!("shard-{k}.csv"))).collect();
    for (k, path) in shards.iter().enumerate() {
        mc.to_csv(path, &CsvOptions { shard: Some((k as u64 + 1, 2)), force: true, ..Default::default() })?;
    }
    // shard 2 interrupted: cut in the middle of a row, then resumed
    let text = std::fs::read(&shards[1])?;
    std::fs::write(&shards[1], &text[..text.len() * 2 / 5])?;
    mc.to_csv(&shards[1], &CsvOptions { shard: Some((2, 2)), resume: true, ..Default::default() })?;
    let merged = dir.join("merged.csv");
    let rows = merge(&shards, &merged, |p| p.with_extension("id"), true)?;
    let same = std::fs::read(&whole)? == std::fs::read(&merged)?;
    println!("shards merged: {rows} rows, identical to the single run: {same}");
    if !same {
        return Err("the merged shards differ from the single run".into());
    }

    // a 161 x 161 grid, simulated only where neighbouring outcomes disagree
    let grid = sweep(Sampler::Grid, 161 * 161)?;
    let (refined, info) = grid.refine(4)?;
    println!(
        "refinement: {} of {} grid points simulated, basin area {:.4} ({} rows)",
        info.simulated,
        info.full_grid,
        info.basin_area_fraction,
        refined.len()
    );

    // --- 2. the flexible-joint robot of the backstepping paper, motors at the static balance ---
    let robot = FlexJoint2::default();
    let backstepping = TriangularBackstepping::new(robot.clone(), vec![4.0; 8], true)?;
    let factory =
        StateSweep::new(Arc::new(robot), Arc::new(backstepping), vec![0.0; 8], SimConfig { t_end: 30.0, ..SimConfig::default() })?
            .with_generator(StaticBalance);
    let space = Space::new(Sampler::Grid, 5 * 5).axis("q1_1", -1.0, 1.0).axis("q1_2", -1.0, 1.0);
    let robot_sweep = MonteCarlo::new(factory, space)?.threads(2);
    let rows = robot_sweep.collect()?;
    let worst = rows.iter().map(|r| r.max_abs_input).fold(0.0f64, f64::max);
    let converged = rows.iter().filter(|r| r.verdict.is_success()).count();
    println!("flexjoint2 backstepping, motors balanced: {converged} of {} converge, peak |tau| {worst:.1} N m", rows.len());
    for r in rows.iter().filter(|r| !r.verdict.is_success()) {
        println!(
            "  not converged: q1_1 = {}, q1_2 = {}: {} at t = {:.2}, |x - x_e| = {:.2e}",
            r.values[0], r.values[1], r.verdict, r.t_final, r.final_norm
        );
    }

    // --- 3. a parameter sweep: every sample its own robot and controller ---------
    let sim = SimConfig { t_end: 10.0, domain_limit: 1e3, ..SimConfig::default() };
    let family = move |v: &[f64]| -> Result<Case, String> {
        let robot = FlexJoint2 { k2: v[0], ..FlexJoint2::default() };
        let law = FlexJoint2Backstepping::new(&robot, [4.0; 8]).map_err(|e| e.to_string())?;
        let mut x0 = law.equilibrium().to_vec();
        x0[1] += v[1]; // the second link's angle off its rest
        Ok(Case { plant: Arc::new(robot), controller: Arc::new(law), x0, sim: sim.clone() })
    };
    let space = Space::new(Sampler::Sobol, 64).axis("k2", 50.0, 400.0).axis("dq1_2", -0.5, 0.5);
    let batched = MonteCarlo::new(family.clone(), space.clone())?.threads(2);
    let (t0, rows) = (std::time::Instant::now(), batched.collect()?);
    let t_batched = t0.elapsed().as_secs_f64();
    let (t0, alone) = (std::time::Instant::now(), MonteCarlo::new(family, space)?.threads(2).batched(false).collect()?);
    let t_alone = t0.elapsed().as_secs_f64();
    let converged = rows.iter().filter(|r| r.verdict.is_success()).count();
    let same = rows.iter().zip(&alone).all(|(a, b)| batched.line(a) == batched.line(b));
    println!(
        "stiffness sweep: {converged} of {} converge; batched {t_batched:.2} s, one at a time {t_alone:.2} s; rows identical: {same}",
        rows.len()
    );
    if !same {
        return Err("the batched parameter sweep differs from the one-at-a-time run".into());
    }
    Ok(())
}
