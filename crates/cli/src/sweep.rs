//! `nrfl sweep`, `merge`, `replay`: the scenario file turned into a
//! [`nrfl_sim::montecarlo`] sweep. This module only maps TOML to the
//! library: the `[sweep]` table to a [`Space`], the scenario to a
//! [`CaseFactory`] ([`ScenarioFactory`]), the flags to [`CsvOptions`].

use std::path::{Path, PathBuf};

use anyhow::{Result, anyhow, bail};
use nrfl_sim::montecarlo::{
    Case, CaseFactory, CsvOptions, InitialGenerator, MonteCarlo, Row, Space, StaticBalance, Summary, SummaryBuilder, fnv1a, summarize_file,
};
use nrfl_sim::run::check_problem;
use nrfl_sim::sampling::Sampler;
use serde::{Deserialize, Serialize};

use crate::scenario::{self, Scenario};

pub use nrfl_sim::montecarlo::Summary as SweepSummary;

/// The `[sweep]` table.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    pub n: u64,
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub sampler: Sampler,
    /// State names (`x5`, `q3`), plant parameters (`d3`) or dotted scenario keys (`controller.lambda`).
    pub vary: Vec<String>,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// Adaptive refinement near the basin boundary (grid over 2 coordinates): levels of halving.
    #[serde(default)]
    pub refine: Option<u32>,
    /// Samples per parallel chunk (results are written after each chunk).
    #[serde(default = "default_chunk")]
    pub chunk: u64,
    /// How the coordinates not varied are completed from the varied ones:
    /// `"static-balance"` puts the actuated coordinates (motors) where the
    /// unactuated ones (links) are at rest, $q_2 = q_1 + K_e^{-1}G_1(q_1)$ for a
    /// flexible-joint robot. Default: they keep their `[initial]` values.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub generator: Option<String>,
}

fn default_chunk() -> u64 {
    2048
}

/// Most samples per chunk (two chunks of rows are held in memory).
const MAX_CHUNK: u64 = 1 << 20;

/// Where a varied name lands.
#[derive(Debug, Clone)]
enum Target {
    State(usize),
    Key(Vec<String>),
}

/// A scenario as a case factory: sample values set states of the base
/// scenario's start, or keys of its table (then the scenario is rebuilt).
pub struct ScenarioFactory {
    base_table: toml::Table,
    base: Scenario,
    targets: Vec<Target>,
    generator: Option<Box<dyn InitialGenerator>>,
}

fn set_key(table: &mut toml::Table, path: &[String], v: f64) -> Result<()> {
    let mut cur = table;
    for p in &path[..path.len() - 1] {
        cur = cur
            .entry(p.clone())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or_else(|| anyhow!("sweep.vary: `{}` is not a table", p))?;
    }
    cur.insert(path[path.len() - 1].clone(), toml::Value::Float(v));
    Ok(())
}

impl ScenarioFactory {
    fn scenario_for(&self, values: &[f64]) -> Result<Option<Scenario>> {
        if !self.targets.iter().any(|t| matches!(t, Target::Key(_))) {
            return Ok(None);
        }
        let mut t = self.base_table.clone();
        for (target, &v) in self.targets.iter().zip(values) {
            if let Target::Key(path) = target {
                set_key(&mut t, path, v)?;
            }
        }
        Ok(Some(scenario::build_unchecked(t, &self.base.name)?))
    }

    fn x0(&self, s: &Scenario, values: &[f64]) -> Result<Vec<f64>, String> {
        let mut x0 = s.x0.clone();
        for (target, &v) in self.targets.iter().zip(values) {
            if let Target::State(k) = target {
                x0[*k] = v;
            }
        }
        if let Some(g) = &self.generator {
            g.complete(s.plant.as_ref(), &mut x0)?;
        }
        Ok(x0)
    }

    pub fn base(&self) -> &Scenario {
        &self.base
    }

    /// The full scenario of a sample (for `replay`).
    pub fn scenario(&self, values: &[f64]) -> Result<Scenario> {
        let mut s = match self.scenario_for(values)? {
            Some(s) => s,
            None => scenario::build_unchecked(self.base_table.clone(), &self.base.name)?,
        };
        s.x0 = self.x0(&s, values).map_err(|e| anyhow!("{e}"))?;
        Ok(s)
    }
}

impl CaseFactory for ScenarioFactory {
    fn case(&self, values: &[f64]) -> Result<Case, String> {
        let owned = self.scenario_for(values).map_err(|e| format!("{e:#}"))?;
        let s = owned.as_ref().unwrap_or(&self.base);
        let x0 = self.x0(s, values)?;
        Ok(Case { plant: s.plant.clone(), controller: s.controller.clone(), x0, sim: s.sim.clone() })
    }
}

/// A sweep ready to run, with what the CLI needs besides the library's sweep.
pub struct Sweep {
    pub spec: SweepSpec,
    pub mc: MonteCarlo<ScenarioFactory>,
    /// The resolved scenario text (written beside the samples as the sidecar).
    pub resolved: String,
    pub hash: u64,
}

impl Sweep {
    /// Reads `[sweep]` from a resolved scenario table and checks it once.
    pub fn new(table: toml::Table, name: &str) -> Result<Sweep> {
        let raw = table
            .get("sweep")
            .cloned()
            .ok_or_else(|| anyhow!("the scenario has no [sweep] table: add n, vary, lower, upper (or --set sweep.n=...)"))?;
        let spec: SweepSpec = raw.try_into().map_err(|e: toml::de::Error| {
            // toml names the field at the end (` in `chunk``): lead with the dotted key instead
            let m = e.to_string().split_whitespace().collect::<Vec<_>>().join(" ");
            match m.rsplit_once(" in `").and_then(|(msg, key)| Some((msg, key.strip_suffix('`')?))) {
                Some((msg, key)) => anyhow!("`sweep.{key}`: {msg}"),
                None => anyhow!("sweep: {m}"),
            }
        })?;
        if spec.chunk == 0 || spec.chunk > MAX_CHUNK {
            bail!("`sweep.chunk` = {}: use 1 to {MAX_CHUNK} samples per chunk", spec.chunk);
        }
        let base = scenario::build_unchecked(table.clone(), name)?;
        // settings are checked once here: a bad [sim] must not become a file of `invalid` rows
        base.sim.validate().map_err(|e| anyhow!("{e}"))?;
        let states = base.plant.state_names();
        let plant_keys: Vec<String> = match toml::Value::try_from(base.plant.as_ref()) {
            Ok(toml::Value::Table(t)) => t.keys().filter(|k| *k != "type").cloned().collect(),
            _ => Vec::new(),
        };
        let mut targets = Vec::new();
        for v in &spec.vary {
            if v.contains('.') {
                let path: Vec<String> = v.split('.').map(String::from).collect();
                // the key must name a number the scenario already has: a typo must not sweep nothing
                let mut t = table.clone();
                set_key(&mut t, &path, 1.0).map_err(|e| anyhow!("{e}"))?;
                let exists = path.iter().try_fold(toml::Value::Table(table.clone()), |cur, p| cur.get(p).cloned()).is_some();
                let in_model = path.first().is_some_and(|p| p == "controller") && path.get(1).is_some_and(|p| p == "model");
                if !exists && !in_model {
                    bail!(
                        "`sweep.vary` names `{v}`, which the scenario does not set: vary a key it has (e.g. controller.lambda), or set it in the file first"
                    );
                }
                targets.push(Target::Key(path));
            } else if let Some(i) = states.iter().position(|s| s == v) {
                targets.push(Target::State(i));
            } else if plant_keys.iter().any(|k| k == v) {
                targets.push(Target::Key(vec!["plant".into(), v.clone()]));
            } else {
                bail!(
                    "`sweep.vary` names `{v}`, which is neither a state ({}) nor a plant parameter ({}) nor a dotted key like controller.lambda",
                    states.join(", "),
                    plant_keys.join(", ")
                );
            }
        }
        let generator: Option<Box<dyn InitialGenerator>> = match spec.generator.as_deref() {
            None => None,
            Some("static-balance") => {
                if base.plant.as_lagrangian().is_none() {
                    bail!("`sweep.generator` = \"static-balance\" needs a mechanical plant; this one is not");
                }
                Some(Box::new(StaticBalance))
            }
            Some(other) => bail!("`sweep.generator` = \"{other}\": the known generator is \"static-balance\""),
        };
        let resolved = toml::to_string(&table)?;
        let hash = fnv1a(resolved.as_bytes());
        let space = Space {
            names: spec.vary.clone(),
            lower: spec.lower.clone(),
            upper: spec.upper.clone(),
            sampler: spec.sampler,
            n: spec.n,
            seed: spec.seed,
        };
        let factory = ScenarioFactory { base_table: table, base, targets, generator };
        let mc = MonteCarlo::new(factory, space).map_err(|e| anyhow!("{e}"))?.chunk(spec.chunk);
        if let Some(levels) = spec.refine {
            mc.check_refine(levels).map_err(|e| anyhow!("{e}"))?;
        }
        Ok(Sweep { spec, mc, resolved, hash })
    }

    pub fn base(&self) -> &Scenario {
        self.mc.factory().base()
    }

    /// Which varied names are states (their index), for the map's certified boundaries.
    pub fn targets_are_states(&self) -> Vec<Option<usize>> {
        self.mc.factory().targets.iter().map(|t| if let Target::State(k) = t { Some(*k) } else { None }).collect()
    }
}

/// Parses `K/N` with 1 <= K <= N.
pub fn parse_shard(s: &str) -> Result<(u64, u64)> {
    let (k, n) = s.split_once('/').ok_or_else(|| anyhow!("--shard `{s}`: expected K/N, e.g. 2/8"))?;
    let (k, n): (u64, u64) = (
        k.trim().parse().map_err(|_| anyhow!("--shard `{s}`: K is not a whole number"))?,
        n.trim().parse().map_err(|_| anyhow!("--shard `{s}`: N is not a whole number"))?,
    );
    if n == 0 || k == 0 || k > n {
        bail!("--shard `{s}`: need 1 <= K <= N");
    }
    Ok((k, n))
}

/// The sidecar that makes every row replayable.
pub fn sidecar(out: &Path) -> PathBuf {
    let mut s = out.as_os_str().to_owned();
    s.push(".scenario.toml");
    PathBuf::from(s)
}

/// Options of `nrfl sweep`.
pub struct SweepArgs {
    pub out: Option<PathBuf>,
    pub summary: Option<PathBuf>,
    pub map: Option<PathBuf>,
    pub shard: Option<(u64, u64)>,
    pub resume: bool,
    pub force: bool,
    pub threads: Option<usize>,
    pub quiet: bool,
    /// One sample at a time (no SIMD lanes): the same rows, for speed comparisons.
    pub no_batch: bool,
}

fn progress(total: u64, quiet: bool) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if quiet || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(total);
    pb.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} samples  {per_sec}  eta {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    pb
}

/// How a sweep runs besides what it computes (library callers such as the
/// Python binding; the CLI fills it from its flags).
#[derive(Clone, Default)]
pub struct RunControl {
    /// Worker threads (default: all cores); checked like `--threads`.
    pub threads: Option<usize>,
    /// One sample at a time instead of SIMD lanes (same rows).
    pub no_batch: bool,
    /// Called with the rows delivered so far, after every chunk.
    pub progress: Option<std::sync::Arc<dyn Fn(u64) + Send + Sync>>,
    /// Setting it stops the sweep ([`nrfl_sim::montecarlo::SweepError::Interrupted`]).
    pub cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

impl Sweep {
    /// Applies threads, batching, progress and cancellation.
    pub fn configure(self, ctl: &RunControl) -> Result<Sweep> {
        if let Some(t) = ctl.threads
            && (t == 0 || t > nrfl_sim::montecarlo::MAX_THREADS)
        {
            bail!("--threads {t}: use 1 to {}", nrfl_sim::montecarlo::MAX_THREADS);
        }
        let Sweep { spec, mc, resolved, hash } = self;
        let mut mc = mc.batched(!ctl.no_batch);
        if let Some(p) = ctl.progress.clone() {
            mc = mc.on_progress(move |k| p(k));
        }
        if let Some(t) = ctl.threads {
            mc = mc.threads(t);
        }
        if let Some(c) = ctl.cancel.clone() {
            mc = mc.cancel_on(c);
        }
        Ok(Sweep { spec, mc, resolved, hash })
    }

    /// Refuses what refinement cannot do (resume, shards).
    pub fn check_options(&self, shard: Option<(u64, u64)>, resume: bool) -> Result<()> {
        if self.spec.refine.is_some() && (resume || shard.is_some()) {
            bail!("--resume and --shard are not available with sweep.refine");
        }
        Ok(())
    }

    /// Runs the sweep (or shard `K/N`) to the samples file `out` with its
    /// sidecar, exactly as `nrfl sweep --out` does; returns the summary
    /// (`--summary`), with the scenario hash.
    pub fn to_file(&self, out: &Path, shard: Option<(u64, u64)>, resume: bool, force: bool) -> Result<Summary> {
        self.check_options(shard, resume)?;
        let side = sidecar(out);
        let mut summary = if let Some(levels) = self.spec.refine {
            if out.exists() && std::fs::metadata(out)?.len() > 0 && !force {
                bail!("`{}` exists: pass --force to overwrite it", out.display());
            }
            let t0 = std::time::Instant::now();
            let (rows, info) = self.mc.refine(levels).map_err(|e| anyhow!("{e}"))?;
            crate::output::write_atomic(out, |w| {
                writeln!(w, "{}", self.mc.header())?;
                for r in &rows {
                    writeln!(w, "{}", self.mc.line(r))?;
                }
                Ok(())
            })?;
            std::fs::write(&side, &self.resolved)?;
            let mut s = summarize_file(out).map_err(|e| anyhow!("{e}"))?;
            s.timing(info.simulated, t0.elapsed().as_secs_f64(), self.mc.n_threads());
            s.refinement = Some(info);
            s
        } else {
            let opts = CsvOptions { shard, resume, force, sidecar: Some((side, self.resolved.clone())) };
            self.mc.to_csv(out, &opts).map_err(|e| anyhow!("{e}"))?
        };
        summary.scenario_hash = format!("{:016x}", self.hash);
        Ok(summary)
    }

    /// Runs the sweep (or shard `K/N`) in memory: the rows in index order (with
    /// `sweep.refine`, the simulated grid points) and the summary that
    /// [`Sweep::to_file`] would report for them.
    pub fn rows(&self, shard: Option<(u64, u64)>) -> Result<(Vec<Row>, Summary)> {
        self.check_options(shard, false)?;
        let t0 = std::time::Instant::now();
        let (rows, info) = match self.spec.refine {
            Some(levels) => {
                let (rows, info) = self.mc.refine(levels).map_err(|e| anyhow!("{e}"))?;
                (rows, Some(info))
            }
            None => {
                let range = match shard {
                    Some((k, n)) => self.mc.space().shard_range(k, n).map_err(|e| anyhow!("{e}"))?,
                    None => 0..self.spec.n,
                };
                (self.mc.collect_range(range).map_err(|e| anyhow!("{e}"))?, None)
            }
        };
        let mut b = SummaryBuilder::new(self.mc.set_names());
        for r in &rows {
            b.add(r);
        }
        let mut s = b.finish();
        s.timing(info.as_ref().map_or(rows.len() as u64, |i| i.simulated), t0.elapsed().as_secs_f64(), self.mc.n_threads());
        s.refinement = info;
        s.scenario_hash = format!("{:016x}", self.hash);
        Ok((rows, s))
    }
}

/// Runs `nrfl sweep`.
pub fn sweep(file: &Path, set: &[String], args: SweepArgs) -> Result<Summary> {
    let table = scenario::load_table(file, set)?;
    let name = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let sw = Sweep::new(table, &name)?;
    sw.check_options(args.shard, args.resume)?;
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("{name}.samples.csv")));
    let side = sidecar(&out);
    crate::distinct_outputs(
        &[file],
        // --out and its sidecar: `to_file` decides (resume or force); the derived files follow --resume too
        &[
            ("--out", Some(&out), true),
            ("the sidecar (--out + .scenario.toml)", Some(&side), true),
            ("--summary", args.summary.as_ref(), args.force || args.resume),
            ("--map", args.map.as_ref(), args.force || args.resume),
        ],
    )?;
    if args.map.is_some() {
        crate::map::check_axes(&sw.spec.vary, &sw.spec.lower, &sw.spec.upper)?;
    }
    let pb = progress(sw.spec.n, args.quiet);
    let pbc = pb.clone();
    let ctl = RunControl {
        threads: args.threads,
        no_batch: args.no_batch,
        progress: Some(std::sync::Arc::new(move |k| pbc.set_position(k))),
        cancel: None,
    };
    let sw = sw.configure(&ctl)?;
    let summary = sw.to_file(&out, args.shard, args.resume, args.force)?;
    pb.finish_and_clear();
    if let Some(p) = &args.summary {
        crate::output::write_json(p, &summary)?;
    }
    if let Some(p) = &args.map {
        crate::map::draw_map(p, &sw, &out, &summary)?;
    }
    Ok(summary)
}

/// `nrfl sweep --dry-run`: checks the scenario and the sweep,
/// times the first samples, and says how long the whole sweep will take;
/// runs nothing else and writes nothing.
pub fn dry_run(file: &Path, set: &[String], threads: Option<usize>) -> Result<String> {
    let table = scenario::load_table(file, set)?;
    let name = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let sw = Sweep::new(table, &name)?;
    let ctl = RunControl { threads, no_batch: false, progress: None, cancel: None };
    let sw = sw.configure(&ctl)?;
    let n = sw.spec.n;
    // the first samples, on one thread: 64 fill the SIMD lanes a few times over
    let k = n.min(64);
    let t0 = std::time::Instant::now();
    let rows = sw.mc.run_indices(&(0..k).collect::<Vec<_>>());
    let per = t0.elapsed().as_secs_f64() / k as f64;
    let threads = sw.mc.n_threads();
    // (refinement simulates the coarse lattice and the boundary cells: at most the full grid)
    let estimate = per * n as f64 / threads as f64;
    let converged = rows.iter().filter(|r| r.verdict.is_success()).count();
    // how the samples run: the first valid sample and its successor
    let cases: Vec<_> = (0..n.min(64)).filter_map(|i| sw.mc.case(i).ok()).take(2).collect();
    fn sample(c: &nrfl_sim::montecarlo::Case) -> nrfl_sim::batch::Sample<'_> {
        nrfl_sim::batch::Sample { plant: c.plant.as_ref(), controller: c.controller.as_ref(), x0: &c.x0 }
    }
    let plan = match cases.first() {
        Some(first) => nrfl_sim::batch::lane_plan(sample(first), cases.get(1).map(sample), &first.sim),
        None => "no sample of the first 64 builds".to_string(),
    };
    Ok(format!(
        "dry run: {n} samples over {} ({:?}{}), {:.3} ms per sample on one thread ({k} timed, {converged} converged): about {} on {threads} threads; nothing written\nruns {plan}",
        sw.spec.vary.join(", "),
        sw.spec.sampler,
        sw.spec.refine.map(|l| format!(", refine {l}: at most the full grid")).unwrap_or_default(),
        per * 1e3,
        human(estimate)
    ))
}

fn human(s: f64) -> String {
    match s {
        s if s < 120.0 => format!("{s:.0} s"),
        s if s < 7200.0 => format!("{:.0} min", s / 60.0),
        s if s < 172_800.0 => format!("{:.1} h", s / 3600.0),
        s => format!("{:.1} days", s / 86400.0),
    }
}

/// `nrfl merge`: shards of one sweep into the single-run file.
///
/// The sidecar names the sweep, so the merged file must hold all its `n`
/// samples (a refined sweep's count is not known in advance: not checked).
pub fn merge(inputs: &[PathBuf], out: &Path, force: bool) -> Result<u64> {
    let expected = match inputs.first().map(|p| std::fs::read_to_string(sidecar(p))) {
        Some(Ok(text)) => {
            let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
                anyhow!("merge: `{}`: {}", sidecar(&inputs[0]).display(), e.to_string().split_whitespace().collect::<Vec<_>>().join(" "))
            })?;
            let sw = Sweep::new(table, "merge").map_err(|e| anyhow!("merge: `{}`: {e:#}", sidecar(&inputs[0]).display()))?;
            if sw.spec.refine.is_none() { Some(sw.spec.n) } else { None }
        }
        _ => None,
    };
    nrfl_sim::montecarlo::merge_expecting(inputs, out, sidecar, force, expected).map_err(|e| anyhow!("{e}"))
}

/// `nrfl replay`: rebuilds sample `index` of a samples file from its sidecar.
pub fn replay_scenario(samples: &Path, index: u64) -> Result<Scenario> {
    let side = sidecar(samples);
    let text = std::fs::read_to_string(&side)
        .map_err(|_| anyhow!("replay: cannot read `{}` (written beside the samples by `nrfl sweep`)", side.display()))?;
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| anyhow!("replay: `{}`: {e}", side.display()))?;
    let sw = Sweep::new(table, "replay")?;
    if index >= sw.spec.n {
        bail!("replay: index {index} is outside the sweep (n = {})", sw.spec.n);
    }
    let values = sw.mc.values(index);
    let mut s = sw.mc.factory().scenario(&values)?;
    s.name = format!("{} sample {index}", sw.base().name);
    check_problem(&s.problem(), &s.sim).map_err(|e| anyhow!("{e}"))?;
    Ok(s)
}
