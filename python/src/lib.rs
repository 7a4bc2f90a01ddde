//! `nrfl._nrfl`: the Rust side of the Python package `nrfl`.
//!
//! Thin: every function maps Python arguments to the library calls the `nrfl`
//! command line makes (`nrfl_cli::scenario`, `nrfl_cli::sweep`,
//! `nrfl_cli::output`, `nrfl_cli::checks`), so results, files and error
//! messages are the CLI's. The friendly API (result objects, keyword
//! overrides, progress bars) is the pure-Python package `python/nrfl`.
//!
//! Runs release the GIL. Sweeps run on a Rust thread while the calling
//! thread polls for signals every ~100 ms; Ctrl-C sets the sweep's cancel
//! flag (checked before every row reaches the sink) and raises
//! `KeyboardInterrupt` once the chunk in flight is done.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use anyhow::{Result, anyhow, bail};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use nrfl_cli::{output, scenario, sweep};
use nrfl_sim::montecarlo::{Row, Summary, Verdict, read_rows, summarize_file};

// Link the crates that register plants and controllers with typetag: a crate
// that is never referenced is not linked and its tags silently vanish.
use nrfl_controllers as _;
use nrfl_models as _;

pyo3::create_exception!(
    _nrfl,
    ScenarioError,
    PyValueError,
    "Bad input: a scenario, an override, an option or a samples file. The message is the nrfl CLI's one-line error."
);

/// The CLI's one-line form of an error (`nrfl` prints it after `error: `).
fn one_line(e: &anyhow::Error) -> String {
    format!("{e:#}").replace('\n', " ")
}

fn py_err(e: anyhow::Error) -> PyErr {
    ScenarioError::new_err(one_line(&e))
}

/// Where a scenario comes from: a file (`path`), TOML text (`toml`) or a
/// JSON-encoded dict (`json`).
struct Source {
    kind: String,
    text: String,
}

impl Source {
    fn path(&self) -> Option<&Path> {
        (self.kind == "path").then(|| Path::new(&self.text))
    }

    /// The resolved table (overrides applied, as `--set`) and the scenario's fallback name.
    fn table(&self, overrides: &[String]) -> Result<(toml::Table, String)> {
        match self.kind.as_str() {
            "path" => {
                let p = Path::new(&self.text);
                let name = p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                Ok((scenario::load_table(p, overrides)?, name))
            }
            "toml" | "json" => {
                let mut table: toml::Table = if self.kind == "toml" {
                    self.text.parse().map_err(|e: toml::de::Error| {
                        anyhow!("the scenario text is not valid TOML: {}", e.to_string().split_whitespace().collect::<Vec<_>>().join(" "))
                    })?
                } else {
                    let v: serde_json::Value = serde_json::from_str(&self.text).map_err(|e| anyhow!("the scenario dict: {e}"))?;
                    match toml::Value::try_from(v) {
                        Ok(toml::Value::Table(t)) => t,
                        Ok(_) => bail!("the scenario must be a dict of tables ([plant], [controller], ...)"),
                        Err(e) => bail!("the scenario dict cannot be written as TOML (None values?): {e}"),
                    }
                };
                for o in overrides {
                    scenario::apply_override(&mut table, o)?;
                }
                Ok((table, "scenario".to_string()))
            }
            other => bail!("unknown scenario source kind `{other}`"),
        }
    }
}

/// A finished run as a dict: the trajectory as one 2-D array with its header,
/// the column counts, the modes, the outcome and the summary JSON.
fn run_dict<'py>(py: Python<'py>, sc: scenario::Scenario) -> PyResult<Bound<'py, PyDict>> {
    let (r, traj, summary) = py
        .detach(move || -> Result<_> {
            let (r, traj) = output::run(&sc)?;
            let s = output::summary_file(&sc, &r);
            Ok((r.outcome.name().to_string(), traj, serde_json::to_string(&s)?))
        })
        .map_err(py_err)?;
    let d = PyDict::new(py);
    let cols = traj.header.len();
    let data: Vec<f64> = traj.rows.iter().flat_map(|row| row.iter().copied()).collect();
    let arr = PyArray1::from_vec(py, data).reshape([traj.rows.len(), cols - usize::from(traj.modes.is_some())])?;
    d.set_item("data", arr)?;
    d.set_item("header", traj.header.clone())?;
    d.set_item("n_states", traj.n_states)?;
    d.set_item("n_inputs", traj.n_inputs)?;
    d.set_item("n_transformed", traj.n_transformed)?;
    d.set_item("modes", traj.modes.clone())?;
    d.set_item("outcome", r)?;
    d.set_item("summary", summary)?;
    Ok(d)
}

/// Simulates a scenario (what `nrfl simulate` computes).
#[pyfunction]
#[pyo3(signature = (kind, source, overrides))]
fn simulate<'py>(py: Python<'py>, kind: String, source: String, overrides: Vec<String>) -> PyResult<Bound<'py, PyDict>> {
    let src = Source { kind, text: source };
    let sc = py
        .detach(|| -> Result<scenario::Scenario> {
            let (table, name) = src.table(&overrides)?;
            scenario::build(table, &name)
        })
        .map_err(py_err)?;
    run_dict(py, sc)
}

/// Reruns sample `index` of a samples file (what `nrfl replay` computes).
#[pyfunction]
fn replay<'py>(py: Python<'py>, samples: PathBuf, index: u64) -> PyResult<Bound<'py, PyDict>> {
    let sc = py.detach(|| sweep::replay_scenario(&samples, index)).map_err(py_err)?;
    run_dict(py, sc)
}

/// The assumption checks of `nrfl check --json`, as JSON text.
#[pyfunction]
#[pyo3(signature = (kind, source, overrides))]
fn check(py: Python<'_>, kind: String, source: String, overrides: Vec<String>) -> PyResult<String> {
    let src = Source { kind, text: source };
    py.detach(|| -> Result<String> {
        let (table, _) = src.table(&overrides)?;
        Ok(serde_json::to_string(&nrfl_cli::checks(&table)?)?)
    })
    .map_err(py_err)
}

/// The registered type names of a typetag trait object, read from serde's
/// "unknown variant `...`, expected one of `a`, `b`" message: typetag has no
/// public registry listing, but its deserializer names every registered tag.
fn registered<T: ?Sized>(parse: impl Fn(toml::Value) -> Result<Box<T>, toml::de::Error>) -> Vec<String> {
    let mut t = toml::Table::new();
    t.insert("type".into(), toml::Value::String("\u{1}nrfl-no-such-type".into()));
    let msg = match parse(toml::Value::Table(t)) {
        Ok(_) => return Vec::new(),
        Err(e) => e.to_string(),
    };
    let Some(list) = msg.split("expected one of").nth(1).or_else(|| msg.split("expected").nth(1)) else {
        return Vec::new();
    };
    // "`a`, `b`, `c` <location>": the names are the backquoted words joined by ", "
    let mut names = Vec::new();
    let mut rest = list.trim_start();
    while let Some(body) = rest.strip_prefix('`') {
        let Some(end) = body.find('`') else { break };
        names.push(body[..end].to_string());
        match body[end + 1..].strip_prefix(", ") {
            Some(r) => rest = r,
            None => break,
        }
    }
    names.sort();
    names.dedup();
    names
}

/// `{"plants": [...], "controllers": [...]}`: the `type` names registered with typetag.
#[pyfunction]
fn types<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
    let plants = registered::<dyn nrfl_core::Plant>(|v| v.try_into());
    let controllers = registered::<dyn nrfl_core::ControllerSpec>(|v| v.try_into());
    if plants.is_empty() || controllers.is_empty() {
        return Err(PyRuntimeError::new_err("nrfl: the registered plant/controller types could not be listed"));
    }
    let d = PyDict::new(py);
    d.set_item("plants", plants)?;
    d.set_item("controllers", controllers)?;
    Ok(d)
}

/// Joins shard files into the single-run file (what `nrfl merge` does); the number of rows.
#[pyfunction]
#[pyo3(signature = (shards, out, force=false))]
fn merge(py: Python<'_>, shards: Vec<PathBuf>, out: PathBuf, force: bool) -> PyResult<u64> {
    py.detach(|| sweep::merge(&shards, &out, force)).map_err(py_err)
}

/// Rows as columns: `index`, the axes, the result columns, `in_<set>`.
fn columns<'py>(py: Python<'py>, axes: &[String], sets: &[String], rows: &[Row], summary: &Summary) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let mut names: Vec<String> = vec!["index".into()];
    d.set_item("index", PyArray1::from_vec(py, rows.iter().map(|r| r.index).collect()))?;
    for (k, a) in axes.iter().enumerate() {
        d.set_item(a, PyArray1::from_vec(py, rows.iter().map(|r| r.values.get(k).copied().unwrap_or(f64::NAN)).collect()))?;
        names.push(a.clone());
    }
    let outcomes = PyList::new(py, rows.iter().map(|r| r.verdict.name()))?;
    d.set_item("outcome", outcomes)?;
    d.set_item("t_final", PyArray1::from_vec(py, rows.iter().map(|r| r.t_final).collect()))?;
    d.set_item("max_abs_input", PyArray1::from_vec(py, rows.iter().map(|r| r.max_abs_input).collect()))?;
    d.set_item("switches", PyArray1::from_vec(py, rows.iter().map(|r| r.switches as u64).collect()))?;
    d.set_item("final_norm", PyArray1::from_vec(py, rows.iter().map(|r| r.final_norm).collect()))?;
    d.set_item("rhs_evals", PyArray1::from_vec(py, rows.iter().map(|r| r.rhs_evals).collect()))?;
    names.extend(["outcome", "t_final", "max_abs_input", "switches", "final_norm", "rhs_evals"].map(String::from));
    for (k, s) in sets.iter().enumerate() {
        let name = format!("in_{}", s.to_lowercase());
        // an invalid sample has no certificate: False
        d.set_item(&name, PyArray1::from_vec(py, rows.iter().map(|r| r.certified.get(k).copied().unwrap_or(false)).collect()))?;
        names.push(name);
    }
    let out = PyDict::new(py);
    out.set_item("columns", d)?;
    out.set_item("names", names)?;
    out.set_item("summary", serde_json::to_string(summary).map_err(|e| PyRuntimeError::new_err(e.to_string()))?)?;
    out.set_item("converged", rows.iter().filter(|r| r.verdict == Verdict::Converged).count())?;
    Ok(out)
}

/// A samples file as columns, with the summary `nrfl merge --summary` writes.
#[pyfunction]
fn read_samples<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let (axes, sets, rows, summary) = py
        .detach(|| -> Result<_> {
            let (axes, sets, rows) = read_rows(&path).map_err(|e| anyhow!("{e}"))?;
            let s = summarize_file(&path).map_err(|e| anyhow!("{e}"))?;
            Ok((axes, sets, rows, s))
        })
        .map_err(py_err)?;
    columns(py, &axes, &sets, &rows, &summary)
}

/// Runs `work` on its own thread without the GIL; the calling thread polls
/// for signals every ~100 ms (and reports progress). On a signal (Ctrl-C) it
/// sets the cancel flag, waits for the worker to stop and raises the
/// signal's exception (`KeyboardInterrupt`).
fn interruptible<T: Send>(
    py: Python<'_>,
    progress: Option<&Bound<'_, PyAny>>,
    work: impl FnOnce(Arc<AtomicBool>, Arc<AtomicU64>, Arc<AtomicU64>) -> T + Send,
) -> PyResult<T> {
    let cancel = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicU64::new(0));
    let total = Arc::new(AtomicU64::new(0));
    std::thread::scope(|s| {
        let h = {
            let (c, d, t) = (cancel.clone(), done.clone(), total.clone());
            s.spawn(move || work(c, d, t))
        };
        let mut shown = (u64::MAX, u64::MAX);
        let mut failure: Option<PyErr> = None;
        loop {
            let finished = py.detach(|| {
                for _ in 0..20 {
                    if h.is_finished() {
                        return true;
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                h.is_finished()
            });
            if let Some(cb) = progress {
                let now = (done.load(Ordering::Relaxed), total.load(Ordering::Relaxed));
                if now != shown && now.1 > 0 {
                    shown = now;
                    if let Err(e) = cb.call1(now) {
                        failure = Some(e);
                    }
                }
            }
            if finished {
                break;
            }
            if failure.is_none()
                && let Err(e) = py.check_signals()
            {
                failure = Some(e);
            }
            if failure.is_some() {
                cancel.store(true, Ordering::Relaxed);
                break;
            }
        }
        let joined = py.detach(|| h.join());
        match (failure, joined) {
            (Some(e), _) => Err(e),
            (None, Ok(v)) => Ok(v),
            (None, Err(p)) => {
                let msg =
                    p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default();
                Err(PyRuntimeError::new_err(format!("nrfl panicked: {msg}")))
            }
        }
    })
}

/// Runs a sweep (what `nrfl sweep` computes): to the samples file `out` with
/// its sidecar (the same bytes as the CLI), or in memory; the columns and the summary.
#[pyfunction]
#[pyo3(signature = (kind, source, overrides, out=None, shard=None, threads=None, resume=false, force=false, progress=None, no_batch=false))]
#[allow(clippy::too_many_arguments)]
fn run_sweep<'py>(
    py: Python<'py>,
    kind: String,
    source: String,
    overrides: Vec<String>,
    out: Option<PathBuf>,
    shard: Option<(u64, u64)>,
    threads: Option<usize>,
    resume: bool,
    force: bool,
    progress: Option<Bound<'py, PyAny>>,
    no_batch: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let src = Source { kind, text: source };
    let result = interruptible(py, progress.as_ref(), |cancel, done, total| -> Result<_> {
        let (table, name) = src.table(&overrides)?;
        let shard = shard.map(|(k, n)| sweep::parse_shard(&format!("{k}/{n}"))).transpose()?;
        let sw = sweep::Sweep::new(table, &name)?;
        let range = match shard {
            Some((k, n)) => sw.mc.space().shard_range(k, n).map_err(|e| anyhow!("{e}"))?,
            None => 0..sw.spec.n,
        };
        total.store(range.end - range.start, Ordering::Relaxed);
        let ctl = sweep::RunControl {
            threads,
            no_batch,
            progress: Some(Arc::new(move |k| done.store(k, Ordering::Relaxed))),
            cancel: Some(cancel),
        };
        let sw = sw.configure(&ctl)?;
        sw.check_options(shard, resume)?;
        match &out {
            Some(out) => {
                if let Some(p) = src.path()
                    && nrfl_sim::montecarlo::same_file(out, p)
                {
                    bail!("--out `{}` is the scenario file itself: choose another path", out.display());
                }
                let summary = sw.to_file(out, shard, resume, force)?;
                let (axes, sets, rows) = read_rows(out).map_err(|e| anyhow!("{e}"))?;
                Ok((axes, sets, rows, summary))
            }
            None => {
                if resume {
                    bail!("resume needs out= (the samples file to complete)");
                }
                let (rows, summary) = sw.rows(shard)?;
                Ok((sw.mc.space().names.clone(), sw.mc.set_names().to_vec(), rows, summary))
            }
        }
    })?;
    let (axes, sets, rows, summary) = result.map_err(py_err)?;
    columns(py, &axes, &sets, &rows, &summary)
}

/// The Rust side of the `nrfl` Python package.
#[pymodule]
fn _nrfl(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ScenarioError", m.py().get_type::<ScenarioError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(replay, m)?)?;
    m.add_function(wrap_pyfunction!(check, m)?)?;
    m.add_function(wrap_pyfunction!(types, m)?)?;
    m.add_function(wrap_pyfunction!(merge, m)?)?;
    m.add_function(wrap_pyfunction!(read_samples, m)?)?;
    m.add_function(wrap_pyfunction!(run_sweep, m)?)?;
    Ok(())
}
