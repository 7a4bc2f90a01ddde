//! # nrfl-cli
//!
//! The `nrfl` command line as a library: [`run`] parses the arguments and
//! executes, so a crate that registers its own plants (typetag) gets the
//! whole CLI from a one-line `main`.

pub mod animate;
pub mod catalog;
pub mod figures;
pub mod map;
pub mod output;
pub mod plot;
pub mod scenario;
pub mod sweep;
pub mod tune;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

// Link the crates that register plants and controllers with typetag: a crate
// that is never referenced is not linked and its tags silently vanish.
use nrfl_controllers as _;
use nrfl_models as _;

#[derive(Parser)]
#[command(name = "nrfl", version, about = "Nonregular feedback: simulate underactuated plants under the papers' controllers")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate one scenario file.
    Simulate {
        /// Scenario TOML ([plant], [controller], [initial], [sim]).
        file: PathBuf,
        /// Override a key by its dotted path, e.g. --set controller.lambda=2 (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Trajectory CSV: t, states, inputs, transformed coordinates, mode.
        #[arg(long)]
        out: Option<PathBuf>,
        /// PNG of states and inputs against time.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// JSON summary: outcome, t_final, switches, final_state, max_abs_input, ...
        #[arg(long)]
        summary: Option<PathBuf>,
        /// Animated GIF of the mechanism (defaults of `nrfl animate`).
        #[arg(long)]
        animate: Option<PathBuf>,
        /// Overwrite existing output files.
        #[arg(long)]
        force: bool,
    },
    /// Animated GIF of the mechanism (PPR robot, flexible-joint arm) along a trajectory CSV.
    Animate {
        /// Trajectory CSV written by `simulate --out` or `replay --out`.
        traj: PathBuf,
        /// The GIF to write.
        #[arg(long)]
        out: PathBuf,
        /// The scenario whose [plant] made the trajectory (its geometry); without it the
        /// plant is guessed from the CSV's columns with default parameters.
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Frames per second (GIF delays are whole 1/100 s: at most 50).
        #[arg(long, default_value_t = 15.0)]
        fps: f64,
        /// Simulated seconds per second of animation.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// At most this many frames: a longer animation is sped up to fit.
        #[arg(long, default_value_t = 300)]
        max_frames: usize,
        /// Frame size in pixels.
        #[arg(long, value_name = "WxH", default_value = "480x360")]
        size: String,
        /// Start of the simulated time window (default: the first row).
        #[arg(long)]
        from: Option<f64>,
        /// End of the simulated time window (default: the last row).
        #[arg(long)]
        to: Option<f64>,
        /// Overwrite an existing GIF.
        #[arg(long)]
        force: bool,
    },
    /// Monte Carlo over initial states and parameters ([sweep] table), streamed to CSV.
    Sweep {
        file: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Samples CSV, one row per sample in index order (default: NAME.samples.csv).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Summary JSON: outcome counts, basin fraction with its 95% Wilson interval, counterexamples, rate.
        #[arg(long)]
        summary: Option<PathBuf>,
        /// PNG map: 2-D slice with D and W, or basin fraction against one parameter.
        #[arg(long)]
        map: Option<PathBuf>,
        /// Run shard K of N (contiguous index ranges; `nrfl merge` joins them).
        #[arg(long, value_name = "K/N")]
        shard: Option<String>,
        /// Complete an interrupted --out file.
        #[arg(long)]
        resume: bool,
        /// Overwrite an existing --out file.
        #[arg(long)]
        force: bool,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Integrate one sample at a time instead of in SIMD lanes (same results,
        /// bit for bit; for comparing speed).
        #[arg(long)]
        no_batch: bool,
        /// Check everything, time the first samples and estimate the sweep's duration; write nothing.
        #[arg(long)]
        dry_run: bool,
    },
    /// Merge shard CSVs of one sweep into the single-run file.
    Merge {
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        summary: Option<PathBuf>,
        /// Overwrite an existing --out file.
        #[arg(long)]
        force: bool,
    },
    /// Rerun one sample of a sweep as a simulation, with its trajectory.
    Replay {
        samples: PathBuf,
        index: u64,
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        plot: Option<PathBuf>,
        #[arg(long)]
        summary: Option<PathBuf>,
        /// Animated GIF of the mechanism.
        #[arg(long)]
        animate: Option<PathBuf>,
        /// Overwrite existing output files.
        #[arg(long)]
        force: bool,
    },
    /// Report which of the papers' structural assumptions hold for the scenario's plant
    /// (exit 0: all hold, 1: some fail, 2: bad input).
    Check {
        file: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Write the report as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Choose gains by Monte Carlo: run the scenario's [sweep] of starts at every point
    /// of a grid over scenario keys, rank the points by starts converged within the
    /// torque budget, then by median peak |u|, and print the best as scenario keys.
    Tune {
        file: PathBuf,
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// A grid axis, repeatable: KEY=v1,v2,... of numbers or words (e.g. controller.omega=1,1.5,2,3 or controller.design=spectrum,lqr).
        #[arg(long = "grid", value_name = "KEY=V1,V2,...", required = true)]
        grid: Vec<String>,
        /// Starts per point (default: the file's sweep.n).
        #[arg(long)]
        n: Option<u64>,
        /// Torque budget, N m: a converged run whose peak |u| exceeds it does not count.
        #[arg(long)]
        budget: Option<f64>,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Write the ranked points as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Overwrite an existing --json file.
        #[arg(long)]
        force: bool,
    },
    /// List the plant and controller types a scenario may name; with TYPE, its
    /// keys, defaults, units and paper equations.
    List {
        #[arg(value_name = "TYPE")]
        name: Option<String>,
    },
    /// Write a starting scenario for a plant or controller type (to stdout, or --out).
    New {
        #[arg(value_name = "TYPE")]
        name: String,
        #[arg(long)]
        out: Option<PathBuf>,
        /// Overwrite an existing --out file.
        #[arg(long)]
        force: bool,
    },
    /// Regenerate a paper's figures as PNG.
    Figures {
        /// Which paper: `chained` (001: Ge, Sun, Lee, Spong, chained systems and the
        /// PPR robot), `backstepping` (002: Sun, Ge, Lee, the flexible-joint robot)
        /// or `linearization` (000: Ge, Sun, Lee, a 3-link flexible-joint robot).
        #[arg(long)]
        paper: String,
        /// Output folder.
        #[arg(long, default_value = "figures")]
        out: PathBuf,
        /// Overwrite the figures of an earlier run in the folder.
        #[arg(long)]
        force: bool,
    },
}

/// Refuses output paths that name an input or each other (an output must never replace an input).
/// Checked before anything runs, so a bad path fails before any output is written.
/// An existing output is refused unless `overwrite` (the command's `--force`).
pub(crate) fn distinct_outputs(inputs: &[&std::path::Path], outputs: &[(&str, Option<&PathBuf>, bool)]) -> Result<()> {
    let given: Vec<(&str, &PathBuf)> = outputs.iter().filter_map(|(k, p, _)| p.map(|p| (*k, p))).collect();
    for (k, p, overwrite) in outputs.iter().filter_map(|(k, p, o)| p.map(|p| (*k, p, *o))) {
        if !overwrite && p.exists() && !p.is_dir() {
            anyhow::bail!("{k} `{}` exists: pass --force to overwrite it", p.display());
        }
    }
    for (k, p) in &given {
        if p.is_dir() {
            anyhow::bail!("{k} `{}` is a directory: give a file path", p.display());
        }
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty())
            && !dir.is_dir()
        {
            anyhow::bail!("{k} `{}`: the directory `{}` does not exist", p.display(), dir.display());
        }
        if let Some(i) = inputs.iter().find(|i| nrfl_sim::montecarlo::same_file(p, i) || p.as_path() == **i) {
            anyhow::bail!("{k} `{}` is the input `{}`: choose another path", p.display(), i.display());
        }
    }
    for (a, (ka, pa)) in given.iter().enumerate() {
        if let Some((kb, _)) = given[a + 1..].iter().find(|(_, pb)| pa == pb) {
            anyhow::bail!("{ka} and {kb} name the same file `{}`", pa.display());
        }
    }
    Ok(())
}

/// The files `simulate` and `replay` write.
struct Outputs {
    out: Option<PathBuf>,
    plot: Option<PathBuf>,
    summary: Option<PathBuf>,
    animate: Option<PathBuf>,
}

impl Outputs {
    fn check(&self, inputs: &[&std::path::Path], force: bool) -> Result<()> {
        distinct_outputs(
            inputs,
            &[
                ("--out", self.out.as_ref(), force),
                ("--plot", self.plot.as_ref(), force),
                ("--summary", self.summary.as_ref(), force),
                ("--animate", self.animate.as_ref(), force),
            ],
        )
    }
}

fn simulate(file: PathBuf, set: Vec<String>, outputs: Outputs, force: bool) -> Result<()> {
    outputs.check(&[&file], force)?;
    let sc = scenario::load(&file, &set)?;
    run_and_write(sc, outputs)
}

fn run_and_write(sc: scenario::Scenario, outputs: Outputs) -> Result<()> {
    let Outputs { out, plot, summary, animate } = outputs;
    // a plant with no drawing fails before the run
    let mech = animate.as_ref().map(|_| animate::mechanism(sc.plant.as_ref())).transpose()?;
    let (r, traj) = output::run(&sc)?;
    let mut s = output::summary_file(&sc, &r);
    s.undefined = output::undefined_columns(&traj);
    if let Some(p) = &out {
        output::write_csv(p, &traj)?;
    }
    if let Some(p) = &summary {
        output::write_json(p, &s)?;
    }
    if let Some(p) = &plot {
        let names = sc.plant.state_names();
        let inputs = sc.plant.input_names();
        let marks: Vec<f64> = s.switch_log.iter().map(|w| w.t).collect();
        let panels = vec![
            plot::Panel {
                title: "state".into(),
                x_label: "t".into(),
                y_label: "x".into(),
                series: names.iter().map(|n| (n.clone(), traj.series(n))).collect(),
                markers: marks.clone(),
            },
            plot::Panel {
                title: "input".into(),
                x_label: "t".into(),
                y_label: "u".into(),
                series: inputs.iter().map(|n| (n.clone(), traj.series(n))).collect(),
                markers: marks,
            },
        ];
        plot::draw(p, &format!("{}: {} at t = {:.3}", sc.name, s.outcome, s.t_final), &panels)?;
    }
    if let (Some(p), Some(m)) = (&animate, &mech) {
        let w = animate::animate(&traj, m, p, &animate::Options { title: sc.name.clone(), ..Default::default() })?;
        println!("{}: {} frames at {:.2} fps, {:.3} simulated s per s, {} bytes", p.display(), w.frames, w.fps, w.speed, w.bytes);
    }
    println!(
        "{}: {}{} at t = {:.4}, {} switches, |x| = {:.3e}, max |u| = {:.4}",
        sc.name,
        s.outcome,
        s.singular_surface.as_ref().map(|x| format!(" ({x})")).unwrap_or_default(),
        s.t_final,
        s.switches,
        s.final_norm,
        s.max_abs_input
    );
    Ok(())
}

/// The checks of `nrfl check` for a resolved scenario table: the plant's
/// structure checks, then whether the controller accepts the plant (what
/// `nrfl check --json` writes).
pub fn checks(table: &toml::Table) -> Result<Vec<nrfl_models::checks::Check>> {
    let plant_table = table.get("plant").cloned().ok_or_else(|| anyhow::anyhow!("the scenario has no [plant] table"))?;
    let plant: Box<dyn nrfl_core::Plant> = scenario::deserialize_named("plant", &plant_table)?;
    let mut checks = nrfl_models::checks::structure_checks(plant.as_ref());
    // the first line is `validate`: on invalid parameters nothing else is evaluated
    let valid = checks.first().is_some_and(|c| c.holds);
    if valid {
        checks.extend(nrfl_controllers::checks::cascade_checks(plant.as_ref()));
    }
    if valid && table.contains_key("controller") {
        let built = scenario::build_unchecked(table.clone(), "check").map(|_| "the controller accepts this plant".to_string());
        checks.push(nrfl_models::checks::Check {
            assumption: "controller can be built for this plant".into(),
            source: "scenario [controller]".into(),
            holds: built.is_ok(),
            detail: built.unwrap_or_else(|e| format!("{e:#}")),
        });
    }
    Ok(checks)
}

/// Formats poles as `a+bi` with 4 significant digits, conjugates once (`a±bi`).
fn fmt_poles(p: &[(f64, f64)]) -> String {
    let mut out = Vec::new();
    for &(re, im) in p {
        if im < 0.0 {
            continue;
        }
        out.push(if im == 0.0 { format!("{re:.4}") } else { format!("{re:.4}±{im:.4}i") });
    }
    out.join(", ")
}

/// The `design` lines of `nrfl check`: how the gains were chosen, the poles, the
/// closed loop's own linearization at rest (second route), and what it predicts
/// from the scenario's start; `warning:` lines when the prediction leaves
/// `sim.domain_limit` or exceeds the torque limit `sim.input_limit` (if given).
/// For the linearizing controllers of Ge, Sun, Lee (`flexjoint-linearizing`,
/// `cascade-linearizing`) also the spectrum of the open-loop field $X$ at rest; for
/// any other controller that offers [`nrfl_core::Controller::gain_design`] (the
/// backstepping controllers) its rule and predicted poles, and the Lyapunov bound
/// on $z$ from the start. `None` for controllers without a design or a scenario that does not build.
pub fn design_report(table: &toml::Table) -> Option<Vec<String>> {
    let ctable = table.get("controller")?.as_table()?;
    let kind = ctable.get("type")?.as_str()?.to_string();
    let scenario = scenario::build_unchecked(table.clone(), "check").ok()?;
    let plant = scenario.plant.as_ref();
    let mut lines = Vec::new();
    // the planned path's horizon and predicted peak torque (flexjoint-linearizing with regulation = "path")
    let mut path: Option<(f64, f64)> = None;
    let d = if kind == "flexjoint-linearizing" || kind == "cascade-linearizing" {
        let mut spec_table = ctable.clone();
        for k in ["type", "model"] {
            spec_table.remove(k);
        }
        let spec = toml::Value::Table(spec_table);
        let design = if kind == "flexjoint-linearizing" {
            let s: nrfl_controllers::linearizing::flexjoint::FlexJointLinearizingSpec = spec.try_into().ok()?;
            s.build_with_design(plant).map(|(c, d)| {
                path = c.path_prediction(&scenario.x0);
                d
            })
        } else {
            let s: nrfl_controllers::linearizing::cascade::CascadeLinearizingSpec = spec.try_into().ok()?;
            s.build_with_design(plant).map(|(_, d)| d)
        };
        let d = match design {
            Ok(d) => d,
            Err(e) => return Some(vec![format!("design  {kind}: {e}")]),
        };
        lines.push(format!("design  {kind}: {}", d.rule));
        lines.push(format!("design  spectrum of X linearized at rest (u1 = 0): {}", fmt_poles(&d.spectrum)));
        lines.push(format!("design  closed-loop poles: {}", fmt_poles(&d.poles)));
        if let Some((horizon, peak)) = path {
            lines.push(format!(
                "design  planned path from the start: horizon {horizon:.3} s, predicted peak |tau| = {peak:.3e} (the law linearized at rest in z and v: it holds near rest only)"
            ));
        }
        d
    } else {
        let g = scenario.controller.gain_design()?;
        lines.push(format!("design  {kind}: {}", g.rule));
        lines.push(format!("design  poles of the error dynamics linearized at the equilibrium: {}", fmt_poles(&g.poles)));
        if let Some(k) = scenario.controller.coordinates()
            && k.names().len() == g.gains.len() + 1
        {
            // z_1..z_2N and V: along the exact closed loop V' = -sum c z^2 <= 0, so no |z_j| exceeds sqrt(2 V(0))
            let mut z = vec![0.0; g.gains.len() + 1];
            k.transform(&scenario.x0, &mut z);
            let v0 = z[g.gains.len()];
            let z0 = z[..g.gains.len()].iter().fold(0.0f64, |s, v| s.max(v.abs()));
            lines.push(format!(
                "design  from the start: max |z_j(0)| = {z0:.3e}, V(0) = {v0:.3e}; V is nonincreasing (V' = -sum c_j z_j^2), so |z_j(t)| <= {:.3e}",
                (2.0 * v0).sqrt()
            ));
        }
        nrfl_controllers::linearizing::Design { rule: g.rule, spectrum: Vec::new(), poles: g.poles, gains: g.gains }
    };
    match nrfl_controllers::linearizing::predict(plant, scenario.controller.as_ref(), &d, &scenario.x0) {
        Err(e) => lines.push(format!("design  prediction failed: {e}")),
        Ok(p) => {
            lines.push(format!(
                "design  closed loop linearized at rest by central differences: poles {} the design (largest relative distance {:.1e})",
                if p.mismatch < 1e-3 { "match" } else { "DIFFER FROM" },
                p.mismatch
            ));
            if let (Some(z0), Some(h)) = (p.z0_max, p.peak_h) {
                lines.push(format!("design  from the start: max |z_k(0)| = {z0:.3e}; the chain (25) gives peak |z1| = {h:.3e}"));
            }
            lines.push(format!(
                "design  linearized closed loop from the start over {:.1} s: peak |x| = {:.3e}, peak |tau| = {:.3e}",
                p.horizon, p.peak_state, p.peak_torque
            ));
            let limit = scenario.sim.domain_limit;
            if !(p.peak_state <= limit) {
                lines.push(format!("warning: the predicted peak |x| = {:.3e} exceeds sim.domain_limit = {limit:e}", p.peak_state));
            }
            let tmax =
                table.get("sim").and_then(|t| t.get("input_limit")).and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)));
            if let Some(tm) = tmax
                && !(p.peak_torque <= tm)
            {
                lines.push(format!("warning: the predicted peak |tau| = {:.3e} exceeds sim.input_limit = {tm:e}", p.peak_torque));
            }
            if let (Some(tm), Some((_, peak))) = (tmax, path)
                && !(peak <= tm)
            {
                lines.push(format!("warning: the planned path's predicted peak |tau| = {peak:.3e} exceeds sim.input_limit = {tm:e}"));
            }
        }
    }
    Some(lines)
}

/// `nrfl check`: prints [`checks`], writes them as JSON if asked; whether all hold.
fn check(file: &std::path::Path, set: &[String], json: Option<&std::path::Path>) -> Result<bool> {
    let table = scenario::load_table(file, set)?;
    let checks = checks(&table)?;
    for c in &checks {
        println!("{:5} {:<62} [{}] {}", if c.holds { "holds" } else { "FAILS" }, c.assumption, c.source, c.detail);
    }
    for line in design_report(&table).unwrap_or_default() {
        println!("{line}");
    }
    if let Some(p) = json {
        output::write_json(p, &checks)?;
    }
    Ok(checks.iter().all(|c| c.holds))
}

/// Runs the `nrfl` command line; errors print as one line and exit with code 2.
pub fn run() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            if !e.use_stderr() {
                // --help, --version
                let _ = e.print();
                return ExitCode::SUCCESS;
            }
            // a usage error: one line, as every other error (clap adds a blank
            // line and a hint; the hint is kept on the same line)
            let text = e.render().to_string();
            let parts: Vec<&str> = text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with("Usage:")).collect();
            eprintln!("{}", if parts.is_empty() { "error: bad command line".to_string() } else { parts.join(" ") });
            return ExitCode::from(2);
        }
    };
    if let Command::Check { file, set, json } = &cli.command {
        return match check(file, set, json.as_deref()) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::from(1),
            Err(e) => {
                eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
                ExitCode::from(2)
            }
        };
    }
    let result = match cli.command {
        Command::Check { .. } => unreachable!("handled above"),
        Command::Simulate { file, set, out, plot, summary, animate, force } => {
            simulate(file, set, Outputs { out, plot, summary, animate }, force)
        }
        Command::Animate { traj, out, scenario, fps, speed, max_frames, size, from, to, force } => (|| {
            let inputs: Vec<&std::path::Path> = std::iter::once(traj.as_path()).chain(scenario.as_deref()).collect();
            distinct_outputs(&inputs, &[("--out", Some(&out), force)])?;
            let (width, height) = animate::parse_size(&size)?;
            let o = animate::Options { fps, speed, max_frames, width, height, from, to, title: String::new() };
            let w = animate::animate_file(&traj, scenario.as_deref(), &out, &o)?;
            println!("{}: {} frames at {:.2} fps, {:.3} simulated s per s, {} bytes", out.display(), w.frames, w.fps, w.speed, w.bytes);
            Ok(())
        })(),
        Command::List { name: None } => {
            print!("{}", catalog::list_all());
            Ok(())
        }
        Command::List { name: Some(name) } => catalog::describe(&name).map(|s| print!("{s}")),
        Command::New { name, out, force } => (|| {
            let text = catalog::new_scenario(&name)?;
            match out {
                None => print!("{text}"),
                Some(p) => {
                    distinct_outputs(&[], &[("--out", Some(&p), force)])?;
                    output::write_atomic(&p, |w| w.write_all(text.as_bytes()).map_err(Into::into))?;
                }
            }
            Ok(())
        })(),
        Command::Sweep { file, set, threads, dry_run: true, .. } => sweep::dry_run(&file, &set, threads).map(|s| println!("{s}")),
        Command::Sweep { file, set, out, summary, map, shard, resume, force, threads, quiet, no_batch, dry_run: false } => (|| {
            let shard = shard.as_deref().map(sweep::parse_shard).transpose()?;
            let s = sweep::sweep(&file, &set, sweep::SweepArgs { out, summary, map, shard, resume, force, threads, quiet, no_batch })?;
            println!(
                "{} samples: basin {:.4} [{:.4}, {:.4}], {} counterexamples, {:.0} traj/s on {} threads, outcomes {:?}",
                s.n, s.basin_fraction, s.basin_wilson95.0, s.basin_wilson95.1, s.n_counterexamples, s.traj_per_s, s.threads, s.outcomes
            );
            if let Some(r) = &s.refinement {
                println!(
                    "refinement: {} simulations instead of {} ({:.1}%), basin area {:.4}",
                    r.simulated,
                    r.full_grid,
                    100.0 * r.simulated as f64 / r.full_grid as f64,
                    r.basin_area_fraction
                );
            }
            Ok(())
        })(),
        Command::Tune { file, set, grid, n, budget, threads, json, force } => (|| {
            let axes = grid.iter().map(|g| tune::parse_axis(g)).collect::<Result<Vec<_>>>()?;
            if let Some(p) = &json {
                distinct_outputs(&[&file], &[("--json", Some(p), force)])?;
            }
            let budget = budget.unwrap_or(f64::INFINITY);
            let points = tune::tune(&file, &set, &axes, n, budget, threads)?;
            print!("{}", tune::report(&points, budget));
            if let Some(p) = &json {
                output::write_json(p, &points)?;
            }
            Ok(())
        })(),
        Command::Merge { shards, out, summary, force } => (|| {
            let n = sweep::merge(&shards, &out, force)?;
            if let Some(p) = summary {
                let s = nrfl_sim::montecarlo::summarize_file(&out).map_err(|e| anyhow::anyhow!("{e}"))?;
                output::write_json(&p, &s)?;
            }
            println!("merged {n} samples into {}", out.display());
            Ok(())
        })(),
        Command::Replay { samples, index, out, plot, summary, animate, force } => {
            let side = sweep::sidecar(&samples);
            let outputs = Outputs { out, plot, summary, animate };
            outputs
                .check(&[&samples, &side], force)
                .and_then(|_| sweep::replay_scenario(&samples, index))
                .and_then(|sc| run_and_write(sc, outputs))
        }
        Command::Figures { paper, out, force } => figures::figures(&paper, &out, force).map(|summaries| {
            for s in summaries {
                println!("{}: {} at t = {:.3}, {} switches", s.scenario, s.outcome, s.t_final, s.switches);
            }
            println!("figures written to {}", out.display());
        }),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::from(2)
        }
    }
}
