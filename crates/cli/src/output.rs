//! Running a scenario and writing what it produced: the trajectory (CSV), the
//! summary (JSON).

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use std::collections::BTreeMap;

use nrfl_sim::{RunSummary, simulate};
use serde::Serialize;

use crate::scenario::Scenario;

/// A trajectory in memory: one row per output point.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// `t`, states, inputs, transformed coordinates, `mode` (switching controllers).
    pub header: Vec<String>,
    pub rows: Vec<Vec<f64>>,
    pub n_states: usize,
    pub n_inputs: usize,
    pub n_transformed: usize,
    /// Mode names, parallel to `rows`, for switching controllers.
    pub modes: Option<Vec<String>>,
}

impl Trajectory {
    /// Column `name` as (t, value) pairs.
    pub fn series(&self, name: &str) -> Vec<(f64, f64)> {
        match self.header.iter().position(|h| h == name) {
            Some(j) => self.rows.iter().map(|r| (r[0], r[j])).collect(),
            None => Vec::new(),
        }
    }
}

/// The run's summary as written to `--summary`.
#[derive(Debug, Clone, Serialize)]
pub struct SummaryFile {
    pub scenario: String,
    pub outcome: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub singular_surface: Option<String>,
    pub t_final: f64,
    pub switches: usize,
    pub switch_log: Vec<nrfl_sim::run::Switch>,
    pub initial_state: Vec<f64>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub initial_transformed: Vec<f64>,
    pub final_state: Vec<f64>,
    pub final_norm: f64,
    pub max_abs_input: f64,
    /// Membership of the initial state in the controller's certified sets
    /// (`in_d`, `in_w` for the chained-form paper's (25)), and when the theory says the run
    /// reaches the singular surface (`singular_time`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub certificate: Option<BTreeMap<String, serde_json::Value>>,
    pub rhs_evaluations: u64,
    pub steps: u64,
    pub rejected_steps: u64,
    /// Trajectory columns with undefined (empty) entries, and why.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub undefined: Vec<Undefined>,
}

/// A trajectory column with entries that are not defined.
#[derive(Debug, Clone, Serialize)]
pub struct Undefined {
    pub column: String,
    pub rows: usize,
    pub reason: String,
}

/// The columns of `t` with non-finite entries (written empty by [`write_csv`]).
pub fn undefined_columns(t: &Trajectory) -> Vec<Undefined> {
    let first_transformed = 1 + t.n_states + t.n_inputs;
    (0..t.header.len().min(t.rows.first().map_or(0, |r| r.len())))
        .filter_map(|j| {
            let rows = t.rows.iter().filter(|r| !r[j].is_finite()).count();
            (rows > 0).then(|| Undefined {
                column: t.header[j].clone(),
                rows,
                reason: if j >= first_transformed {
                    "the controller's transformed coordinate is undefined there (on or at its singular surface, e.g. z4..z6 of (18) at x5 = 0)".into()
                } else {
                    "not finite".into()
                },
            })
        })
        .collect()
}

/// Simulates a scenario and keeps the trajectory.
pub fn run(s: &Scenario) -> Result<(RunSummary, Trajectory)> {
    let plant = s.plant.as_ref();
    let c = s.controller.as_ref();
    let mut header = vec!["t".to_string()];
    header.extend(plant.state_names());
    header.extend(plant.input_names());
    let coords = c.coordinates();
    let tnames = coords.map(|k| k.names()).unwrap_or_default();
    header.extend(tnames.iter().cloned());
    let switching = c.switching().is_some();
    let mut rows = Vec::new();
    let mut modes = Vec::new();
    let mut tbuf = vec![0.0; tnames.len()];
    let summary = simulate(&s.problem(), &s.sim, &mut |r| {
        let mut row = Vec::with_capacity(header.len());
        row.push(r.t);
        row.extend_from_slice(r.x);
        row.extend_from_slice(r.u);
        if let Some(k) = coords {
            k.transform(r.x, &mut tbuf);
        }
        row.extend_from_slice(&tbuf);
        rows.push(row);
        if switching {
            modes.push(nrfl_core::mode_name(c, r.mode));
        }
    })?;
    if switching {
        header.push("mode".into());
    }
    let traj = Trajectory {
        header,
        rows,
        n_states: plant.n_states(),
        n_inputs: plant.n_inputs(),
        n_transformed: tnames.len(),
        modes: switching.then_some(modes),
    };
    Ok((summary, traj))
}

pub fn summary_file(s: &Scenario, r: &RunSummary) -> SummaryFile {
    let c = s.controller.as_ref();
    let t0 = match c.coordinates() {
        Some(k) => {
            let mut t0 = vec![0.0; k.names().len()];
            k.transform(&s.x0, &mut t0);
            t0
        }
        None => Vec::new(),
    };
    SummaryFile {
        scenario: s.name.clone(),
        outcome: r.outcome.name().into(),
        singular_surface: match &r.outcome {
            nrfl_sim::Outcome::Singular { surface } => Some(surface.clone()),
            _ => None,
        },
        t_final: r.t_final,
        switches: r.switches,
        switch_log: r.switch_log.clone(),
        initial_state: s.x0.clone(),
        initial_transformed: t0,
        final_state: r.final_state.clone(),
        final_norm: r.final_norm,
        max_abs_input: r.max_abs_input,
        certificate: certificate(c, &s.x0),
        rhs_evaluations: r.n_rhs,
        steps: r.n_steps,
        rejected_steps: r.n_rejected,
        undefined: Vec::new(),
    }
}

/// The start's membership in each certified set, and the certified singular time.
fn certificate(c: &dyn nrfl_core::Controller, x0: &[f64]) -> Option<BTreeMap<String, serde_json::Value>> {
    let cert = c.certificate()?;
    let names = cert.sets();
    let mut inside = vec![false; names.len()];
    cert.contains(x0, &mut inside);
    let mut m: BTreeMap<String, serde_json::Value> =
        names.iter().zip(inside).map(|(n, b)| (format!("in_{}", n.to_lowercase()), serde_json::Value::Bool(b))).collect();
    m.insert("singular_time".into(), cert.singular_time(x0).map_or(serde_json::Value::Null, |t| serde_json::json!(t)));
    Some(m)
}

/// Writes `value` to `path` through a temporary file, so a failed write never
/// leaves a truncated output.
pub fn write_atomic(path: &Path, write: impl FnOnce(&mut dyn Write) -> Result<()>) -> Result<()> {
    let tmp = path.with_extension(format!("{}.tmp", path.extension().map(|e| e.to_string_lossy().into_owned()).unwrap_or_default()));
    let result = (|| {
        let f = std::fs::File::create(&tmp).with_context(|| format!("cannot create `{}`", tmp.display()))?;
        let mut w = std::io::BufWriter::new(f);
        write(&mut w)?;
        w.flush()?;
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
        return result;
    }
    std::fs::rename(&tmp, path).with_context(|| format!("cannot write `{}`", path.display()))
}

pub fn write_csv(path: &Path, t: &Trajectory) -> Result<()> {
    write_atomic(path, |w| {
        let mut csv = csv::Writer::from_writer(w);
        csv.write_record(&t.header)?;
        for (i, row) in t.rows.iter().enumerate() {
            // undefined values (transformed coordinates on a singular surface) are written
            // empty, never as NaN; the summary names the columns and why
            let mut rec: Vec<String> = row.iter().map(|v| if v.is_finite() { format!("{v}") } else { String::new() }).collect();
            if let Some(m) = &t.modes {
                rec.push(m[i].clone());
            }
            csv.write_record(&rec)?;
        }
        csv.flush()?;
        Ok(())
    })
}

pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    write_atomic(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value)?;
        writeln!(w)?;
        Ok(())
    })
}
