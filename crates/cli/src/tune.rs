//! `nrfl tune`: gains chosen by Monte Carlo. Every point of a grid over
//! scenario keys (e.g. `controller.omega`, `controller.gamma`, or a choice such as
//! `controller.design=spectrum,lqr`) runs the
//! scenario's `[sweep]` of starts, and the points are ranked by how many starts
//! converge within a torque budget, then by the median peak $|u|$ of those.
//!
//! Why a search and not only a rule: the rules of `nrfl_core::design` and
//! `nrfl_controllers::backstepping::design` fix the poles of the closed loop
//! *linearized* at the equilibrium, but from a spring-loaded start the torque
//! is set by the nonlinear terms (on the 3-link arm under the linearizing law,
//! a start predicted at 98 N m by the linearization peaks at 1.3e4 N m). A
//! sweep of the real closed loop over the starts the user cares about measures
//! exactly what the basin map will show.

use std::path::Path;

use anyhow::{Result, anyhow, bail};

use crate::scenario;
use crate::sweep::{RunControl, Sweep};

/// Most grid points one `tune` runs (each is a whole sweep).
pub const MAX_POINTS: usize = 10_000;

/// A value a grid key takes: a number (a gain, a bandwidth) or a word (a choice
/// such as `controller.design=spectrum,lqr`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum Value {
    Number(f64),
    Word(String),
}

impl Value {
    /// The value as a TOML literal (a word quoted), for `--set` and the report's best point.
    pub fn as_toml(&self) -> String {
        match self {
            Value::Number(x) => format!("{x:?}"),
            Value::Word(w) => format!("\"{w}\""),
        }
    }
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Number(x) => write!(f, "{x}"),
            Value::Word(w) => f.write_str(w),
        }
    }
}

/// One key of the grid and the values it takes.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub key: String,
    pub values: Vec<Value>,
}

/// Parses `KEY=v1,v2,...`: a dotted scenario key and finite numbers or words
/// (letters, digits, `_` and `-`, starting with a letter).
pub fn parse_axis(s: &str) -> Result<Axis> {
    let (key, vals) = s.split_once('=').ok_or_else(|| anyhow!("--grid `{s}`: write KEY=v1,v2,... (e.g. controller.omega=1,2,4)"))?;
    let key = key.trim();
    if !key.contains('.') || key.split('.').any(str::is_empty) {
        bail!("--grid `{s}`: `{key}` is not a dotted scenario key (e.g. controller.omega)");
    }
    let is_word =
        |w: &str| w.starts_with(|c: char| c.is_ascii_alphabetic()) && w.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    let mut values = Vec::new();
    for v in vals.split(',').map(str::trim) {
        match v.parse::<f64>() {
            Ok(x) if x.is_finite() => values.push(Value::Number(x)),
            Ok(_) => bail!("--grid `{s}`: `{v}` is not finite"),
            Err(_) if is_word(v) => values.push(Value::Word(v.to_string())),
            Err(_) => bail!("--grid `{s}`: `{v}` is neither a number nor a word (e.g. controller.design=spectrum,lqr)"),
        }
    }
    Ok(Axis { key: key.to_string(), values })
}

/// One grid point's sweep, summarized.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Point {
    /// The keys and their values at this point, in the order of the axes.
    pub assignment: Vec<(String, Value)>,
    /// Why the scenario could not be built at this point (then no sweep ran).
    pub refused: Option<String>,
    pub n: u64,
    pub converged: u64,
    /// Converged with peak $|u| \le$ the budget.
    pub within_budget: u64,
    /// Median and largest peak $|u|$ over the converged runs (NaN if none).
    pub median_peak: f64,
    pub max_peak: f64,
}

impl Point {
    /// Ranking key, best first: more starts within budget, then a lower median
    /// peak, then a lower largest peak; refused points last.
    fn rank(&self) -> (bool, std::cmp::Reverse<u64>, f64, f64) {
        let nan_last = |x: f64| if x.is_nan() { f64::INFINITY } else { x };
        (self.refused.is_some(), std::cmp::Reverse(self.within_budget), nan_last(self.median_peak), nan_last(self.max_peak))
    }
}

/// The cartesian product of the axes' values, the first axis slowest.
pub fn grid_points(axes: &[Axis]) -> Result<Vec<Vec<(String, Value)>>> {
    if axes.is_empty() {
        bail!("give at least one --grid KEY=v1,v2,...");
    }
    for (i, a) in axes.iter().enumerate() {
        if axes[..i].iter().any(|b| b.key == a.key) {
            bail!("--grid names `{}` twice", a.key);
        }
    }
    let total = axes.iter().try_fold(1usize, |acc, a| acc.checked_mul(a.values.len())).unwrap_or(usize::MAX);
    if total > MAX_POINTS {
        bail!("the grid has {total} points; at most {MAX_POINTS} (each point is a whole sweep)");
    }
    let mut points = vec![Vec::new()];
    for a in axes {
        points =
            points.into_iter().flat_map(|p| a.values.iter().map(move |v| [p.clone(), vec![(a.key.clone(), v.clone())]].concat())).collect();
    }
    Ok(points)
}

/// Runs the scenario's sweep at every grid point (with `n` starts if given,
/// else the file's `sweep.n`) and returns the points ranked, best first.
pub fn tune(file: &Path, set: &[String], axes: &[Axis], n: Option<u64>, budget: f64, threads: Option<usize>) -> Result<Vec<Point>> {
    if !(budget > 0.0) {
        bail!("--budget {budget}: give a positive torque (or leave it out: no budget)");
    }
    let points = grid_points(axes)?;
    let name = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    // the starts must not move with the gains: a grid key may not be swept
    let base = scenario::load_table(file, set)?;
    if let Some(vary) = base.get("sweep").and_then(|s| s.get("vary")).and_then(|v| v.as_array()) {
        for a in axes {
            // plant parameters are varied by their bare name (`k2` is `plant.k2`)
            if vary.iter().filter_map(|v| v.as_str()).any(|v| v == a.key || a.key.strip_prefix("plant.") == Some(v)) {
                bail!("--grid `{}` is also in sweep.vary: tune over keys the sweep does not vary", a.key);
            }
        }
    }
    let ctl = RunControl { threads, ..RunControl::default() };
    let mut out = Vec::with_capacity(points.len());
    for assignment in points {
        let mut sets = set.to_vec();
        sets.extend(assignment.iter().map(|(k, v)| format!("{k}={}", v.as_toml())));
        if let Some(n) = n {
            sets.push(format!("sweep.n={n}"));
        }
        let sweep = scenario::load_table(file, &sets).and_then(|t| Sweep::new(t, &name)).and_then(|s| s.configure(&ctl));
        let sweep = match sweep {
            Ok(s) => s,
            Err(e) => {
                let refused = Some(e.to_string());
                out.push(Point { assignment, refused, n: 0, converged: 0, within_budget: 0, median_peak: f64::NAN, max_peak: f64::NAN });
                continue;
            }
        };
        let (rows, _) = sweep.rows(None)?;
        let mut peaks: Vec<f64> = rows.iter().filter(|r| r.verdict.is_success()).map(|r| r.max_abs_input).collect();
        peaks.sort_by(f64::total_cmp);
        let median_peak = if peaks.is_empty() { f64::NAN } else { peaks[peaks.len() / 2] };
        out.push(Point {
            assignment,
            refused: None,
            n: rows.len() as u64,
            converged: peaks.len() as u64,
            within_budget: peaks.iter().filter(|&&p| p <= budget).count() as u64,
            median_peak,
            max_peak: peaks.last().copied().unwrap_or(f64::NAN),
        });
    }
    // a typo in a grid key refuses every point: one error, not a table of them
    if let Some(Point { refused: Some(e), .. }) = out.first().filter(|_| out.iter().all(|p| p.refused.is_some())) {
        bail!("every grid point was refused; the first: {e}");
    }
    out.sort_by(|a, b| a.rank().partial_cmp(&b.rank()).unwrap_or(std::cmp::Ordering::Equal));
    Ok(out)
}

/// The ranked points as a table, then the best point as TOML to paste.
pub fn report(points: &[Point], budget: f64) -> String {
    let mut s = String::new();
    let ats: Vec<String> =
        points.iter().map(|p| p.assignment.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(" ")).collect();
    let w = ats.iter().map(String::len).max().unwrap_or(0).max(5);
    let budget_text = if budget.is_finite() { format!("<= {budget} N m") } else { "no budget".into() };
    s.push_str(&format!("rank  {:<w$}  converged  within budget ({budget_text})  median |u|  max |u|\n", "point"));
    for (i, (p, at)) in points.iter().zip(&ats).enumerate() {
        match &p.refused {
            Some(e) => s.push_str(&format!("{:>4}  {at:<w$}  refused: {e}\n", i + 1)),
            None => s.push_str(&format!(
                "{:>4}  {at:<w$}  {:>4}/{:<4}  {:>13}        {:>10.3e}  {:>9.3e}\n",
                i + 1,
                p.converged,
                p.n,
                format!("{}/{}", p.within_budget, p.n),
                p.median_peak,
                p.max_peak
            )),
        }
    }
    if let Some(best) = points.first().filter(|p| p.refused.is_none()) {
        s.push_str("best, as scenario keys:\n");
        for (k, v) in &best.assignment {
            s.push_str(&format!("  {k} = {}\n", v.as_toml()));
        }
    }
    s
}
