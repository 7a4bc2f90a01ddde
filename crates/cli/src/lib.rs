//! # nrfl-cli
//!
//! The `nrfl` command line as a library: [`run`] parses the arguments and
//! executes, so a crate that registers its own plants (typetag) gets the
//! whole CLI from a one-line `main`.

pub mod figures;
pub mod output;
pub mod plot;
pub mod scenario;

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
    },
    /// Regenerate a paper's figures as PNG.
    Figures {
        /// Which paper: 001.
        #[arg(long)]
        paper: String,
        /// Output folder.
        #[arg(long, default_value = "figures")]
        out: PathBuf,
    },
}

fn simulate(file: PathBuf, set: Vec<String>, out: Option<PathBuf>, plot: Option<PathBuf>, summary: Option<PathBuf>) -> Result<()> {
    let sc = scenario::load(&file, &set)?;
    let (r, traj) = output::run(&sc)?;
    let s = output::summary_file(&sc, &r);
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

/// Runs the `nrfl` command line; errors print as one line and exit with code 2.
pub fn run() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    let result = match cli.command {
        Command::Simulate { file, set, out, plot, summary } => simulate(file, set, out, plot, summary),
        Command::Figures { paper, out } => figures::figures(&paper, &out).map(|summaries| {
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
