//! `nrfl sweep`, `merge`, `replay`: Monte Carlo over initial states and
//! parameters, streamed to CSV in index order, resumable, shardable.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use nrfl_sim::run::{check_problem, simulate, Outcome, SimError};
use nrfl_sim::sampling::{Sampler, UnitCube};
use nrfl_sim::sweep::{run_ordered_batches, wilson_interval, Z95};
use serde::{Deserialize, Serialize};

use crate::scenario::{self, Scenario};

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
}

fn default_chunk() -> u64 {
    2048
}

/// Where a varied name lands.
#[derive(Debug, Clone)]
enum Target {
    State(usize),
    Key(Vec<String>),
}

/// A sweep ready to run: the base scenario and how sample $i$ is made.
pub struct Sweep {
    pub spec: SweepSpec,
    base_table: toml::Table,
    base: Scenario,
    targets: Vec<Target>,
    cube: UnitCube,
    pub hash: u64,
    has_certificate: bool,
}

/// One sample's result row.
#[derive(Debug, Clone)]
pub struct Row {
    pub index: u64,
    pub values: Vec<f64>,
    pub outcome: String,
    pub t_final: f64,
    pub max_abs_input: f64,
    pub switches: usize,
    pub final_norm: f64,
    pub rhs_evals: u64,
    pub in_d: Option<bool>,
    pub in_w: Option<bool>,
}

impl Row {
    /// A sample that could not be run (its scenario or start is invalid).
    fn invalid(index: u64, values: Vec<f64>) -> Row {
        Row {
            index,
            values,
            outcome: "invalid".into(),
            t_final: 0.0,
            max_abs_input: 0.0,
            switches: 0,
            final_norm: f64::NAN,
            rhs_evals: 0,
            in_d: None,
            in_w: None,
        }
    }
}

/// FNV-1a, 64 bit: a stable hash of the resolved scenario text.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ *b as u64).wrapping_mul(0x0000_0100_0000_01b3))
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

impl Sweep {
    /// Reads `[sweep]` from a resolved scenario table and checks it once.
    pub fn new(table: toml::Table, name: &str) -> Result<Sweep> {
        let raw = table
            .get("sweep")
            .cloned()
            .ok_or_else(|| anyhow!("the scenario has no [sweep] table: add n, vary, lower, upper (or --set sweep.n=...)"))?;
        let spec: SweepSpec = raw.try_into().map_err(|e: toml::de::Error| anyhow!("sweep: {}", e.to_string().split_whitespace().collect::<Vec<_>>().join(" ")))?;
        let d = spec.vary.len();
        if spec.n == 0 {
            bail!("`sweep.n` must be at least 1");
        }
        if d == 0 {
            bail!("`sweep.vary` is empty: name at least one state coordinate or plant parameter");
        }
        if spec.lower.len() != d || spec.upper.len() != d {
            bail!("`sweep.lower` and `sweep.upper` need {d} entries (one per `sweep.vary` name), got {} and {}", spec.lower.len(), spec.upper.len());
        }
        for k in 0..d {
            let (lo, hi) = (spec.lower[k], spec.upper[k]);
            if !lo.is_finite() || !hi.is_finite() {
                bail!("`sweep.lower[{k}]`/`sweep.upper[{k}]` ({}) must be finite", spec.vary[k]);
            }
            if lo > hi {
                bail!("`sweep.lower[{k}]` = {lo} > `sweep.upper[{k}]` = {hi} for `{}`: swap them", spec.vary[k]);
            }
        }
        let base = scenario::build_unchecked(table.clone(), name)?;
        let states = base.plant.state_names();
        let plant_keys: Vec<String> = match toml::Value::try_from(&base.plant) {
            Ok(toml::Value::Table(t)) => t.keys().filter(|k| *k != "type").cloned().collect(),
            _ => Vec::new(),
        };
        let mut targets = Vec::new();
        for v in &spec.vary {
            if v.contains('.') {
                targets.push(Target::Key(v.split('.').map(String::from).collect()));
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
        if let Some(levels) = spec.refine {
            if spec.sampler != Sampler::Grid || d != 2 {
                bail!("`sweep.refine` needs sampler = \"grid\" over exactly 2 coordinates");
            }
            let m = (spec.n as f64).sqrt().round() as u64;
            let step = 1u64 << levels.min(30);
            if m * m != spec.n || m < 2 || (m - 1) % step != 0 {
                bail!("`sweep.refine` = {levels}: the grid side m = sqrt(n) must satisfy (m - 1) divisible by 2^{levels}, e.g. n = {}", (4 * step + 1).pow(2));
            }
        }
        let cube = UnitCube::new(spec.sampler, spec.n, d, spec.seed).map_err(|e| anyhow!("{e}"))?;
        let hash = fnv1a(toml::to_string(&table).unwrap_or_default().as_bytes());
        let has_certificate = base.controller.certify(&base.x0).is_some();
        Ok(Sweep { spec, base_table: table, base, targets, cube, hash, has_certificate })
    }

    /// The varied values of sample `i`.
    pub fn values(&self, i: u64) -> Vec<f64> {
        let mut u = vec![0.0; self.spec.vary.len()];
        self.cube.point(i, &mut u);
        u.iter().enumerate().map(|(k, &t)| self.spec.lower[k] + t * (self.spec.upper[k] - self.spec.lower[k])).collect()
    }

    /// The scenario of sample `i` (rebuilt only when a parameter is varied).
    pub fn scenario(&self, i: u64) -> Result<Option<Scenario>> {
        let values = self.values(i);
        if !self.targets.iter().any(|t| matches!(t, Target::Key(_))) {
            return Ok(None);
        }
        let mut t = self.base_table.clone();
        for (target, &v) in self.targets.iter().zip(&values) {
            if let Target::Key(path) = target {
                set_key(&mut t, path, v)?;
            }
        }
        Ok(Some(scenario::build_unchecked(t, &self.base.name)?))
    }

    /// The initial state of sample `i` in scenario `s`.
    fn x0(&self, s: &Scenario, values: &[f64]) -> Vec<f64> {
        let mut x0 = s.x0.clone();
        for (target, &v) in self.targets.iter().zip(values) {
            if let Target::State(k) = target {
                x0[*k] = v;
            }
        }
        x0
    }

    /// Runs sample `i` to its outcome.
    pub fn run_sample(&self, i: u64) -> Row {
        let values = self.values(i);
        let owned = match self.scenario(i) {
            Ok(s) => s,
            Err(_) => return Row::invalid(i, values),
        };
        let s = owned.as_ref().unwrap_or(&self.base);
        let x0 = self.x0(s, &values);
        let problem = nrfl_sim::SimProblem { plant: s.plant.as_ref(), controller: s.controller.as_ref(), x0: &x0, t0: 0.0 };
        let result = check_problem(&problem, &s.sim).and_then(|_| simulate(&problem, &s.sim, &mut |_| {}));
        Self::row(i, values, s, &x0, result)
    }

    /// Runs the samples `range` to their outcomes: batched across SIMD lanes
    /// when only initial states vary and the closed loop is batchable
    /// ([`nrfl_sim::batch`]), else one by one. The rows are the same either way.
    pub fn run_batch(&self, range: std::ops::Range<u64>) -> Vec<Row> {
        self.run_indices(&range.collect::<Vec<_>>())
    }

    /// [`Sweep::run_batch`] for any list of sample indices (refinement visits scattered ones).
    pub fn run_indices(&self, indices: &[u64]) -> Vec<Row> {
        let s = &self.base;
        let states_only = self.targets.iter().all(|t| matches!(t, Target::State(_)));
        if !states_only || !nrfl_sim::batch::batchable(s.plant.as_ref(), s.controller.as_ref(), &s.sim) {
            return indices.iter().map(|&i| self.run_sample(i)).collect();
        }
        let values: Vec<Vec<f64>> = indices.iter().map(|&i| self.values(i)).collect();
        let x0s: Vec<Vec<f64>> = values.iter().map(|v| self.x0(s, v)).collect();
        let results = nrfl_sim::batch::simulate_many(s.plant.as_ref(), s.controller.as_ref(), &x0s, 0.0, &s.sim);
        indices
            .iter()
            .zip(values)
            .zip(x0s.iter().zip(results))
            .map(|((&i, v), (x0, r))| Self::row(i, v, s, x0, r))
            .collect()
    }

    /// A sample's row from its run.
    fn row(i: u64, values: Vec<f64>, s: &Scenario, x0: &[f64], result: Result<nrfl_sim::RunSummary, SimError>) -> Row {
        let mut row = Row::invalid(i, values);
        if let Some(m) = s.controller.certify(x0) {
            row.in_d = Some(m.in_d);
            row.in_w = Some(m.in_w);
        }
        match result {
            Ok(r) => {
                row.outcome = r.outcome.name().into();
                row.t_final = r.t_final;
                row.max_abs_input = r.max_abs_input;
                row.switches = r.switches;
                row.final_norm = r.final_norm;
                row.rhs_evals = r.n_rhs;
            }
            Err(SimError::InitialSingular { .. }) => {
                row.outcome = Outcome::Singular { surface: String::new() }.name().into();
                row.final_norm = x0.iter().map(|v| v * v).sum::<f64>().sqrt();
            }
            Err(_) => row.outcome = "invalid".into(),
        }
        row
    }

    pub fn header(&self) -> String {
        let mut h = vec!["index".to_string()];
        h.extend(self.spec.vary.iter().cloned());
        h.extend(["outcome", "t_final", "max_abs_input", "switches", "final_norm", "rhs_evals"].map(String::from));
        if self.has_certificate {
            h.push("in_d".into());
            h.push("in_w".into());
        }
        h.join(",")
    }

    pub fn line(&self, r: &Row) -> String {
        let mut f = vec![r.index.to_string()];
        f.extend(r.values.iter().map(|v| format!("{v}")));
        f.push(r.outcome.clone());
        f.extend([format!("{}", r.t_final), format!("{}", r.max_abs_input), r.switches.to_string(), format!("{}", r.final_norm), r.rhs_evals.to_string()]);
        if self.has_certificate {
            let b = |v: Option<bool>| v.map(|b| b.to_string()).unwrap_or_default();
            f.push(b(r.in_d));
            f.push(b(r.in_w));
        }
        f.join(",")
    }

    /// The indices of shard `k` of `n_shards` (1-based): a contiguous range, so merged
    /// shards are the single-run file.
    pub fn shard_range(&self, k: u64, n_shards: u64) -> std::ops::Range<u64> {
        let n = self.spec.n as u128;
        ((n * (k as u128 - 1) / n_shards as u128) as u64)..((n * k as u128 / n_shards as u128) as u64)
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

/// Reads an existing partial output: checks the header and that rows are the
/// contiguous indices from `range.start`, drops a torn last line, and returns
/// the next index and the byte length of the valid prefix.
fn scan_existing(path: &Path, header: &str, range: &std::ops::Range<u64>, n_fields: usize) -> Result<(u64, u64)> {
    let f = File::open(path).with_context(|| format!("--resume: cannot read `{}`", path.display()))?;
    let mut r = BufReader::new(f);
    let mut line = String::new();
    let mut valid = 0u64;
    let mut next = range.start;
    let mut lineno = 0;
    loop {
        line.clear();
        let k = r.read_line(&mut line)?;
        if k == 0 {
            break;
        }
        lineno += 1;
        if !line.ends_with('\n') {
            break; // torn write from an interruption: rewritten below
        }
        let body = line.trim_end_matches('\n');
        if lineno == 1 {
            if body != header {
                bail!("--resume: `{}` has a different header: it is not an output of this sweep", path.display());
            }
        } else {
            let fields: Vec<&str> = body.split(',').collect();
            let idx: Option<u64> = fields.first().and_then(|s| s.parse().ok());
            if fields.len() != n_fields || idx != Some(next) {
                bail!("--resume: `{}` line {lineno} is corrupt (expected sample {next} with {n_fields} fields); nothing was changed", path.display());
            }
            next += 1;
        }
        valid += k as u64;
    }
    if lineno == 0 || valid == 0 {
        bail!("--resume: `{}` is empty or has no complete header; nothing was changed", path.display());
    }
    if next > range.end {
        bail!("--resume: `{}` has more rows than this shard; nothing was changed", path.display());
    }
    Ok((next, valid))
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

/// What `summary.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct SweepSummary {
    pub n: u64,
    pub outcomes: BTreeMap<String, u64>,
    pub basin_fraction: f64,
    pub basin_wilson95: (f64, f64),
    #[serde(skip_serializing_if = "Option::is_none")]
    pub in_d: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub in_w: Option<u64>,
    /// Indices of samples in D or W whose run failed (reached a singular surface,
    /// diverged, left the domain, ...; replay each with `nrfl replay`), first 1000.
    pub counterexamples: Vec<u64>,
    pub n_counterexamples: u64,
    /// Samples in D or W that neither converged nor failed by `sim.t_end` (timed out).
    pub inconclusive: u64,
    pub mean_rhs_evals: f64,
    pub simulated_this_run: u64,
    pub wall_time_s: f64,
    pub traj_per_s: f64,
    pub threads: usize,
    pub version: String,
    pub scenario_hash: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refinement: Option<Refinement>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Refinement {
    pub levels: u32,
    pub full_grid: u64,
    pub simulated: u64,
    /// Area-weighted basin fraction over the leaf cells of the refinement.
    pub basin_area_fraction: f64,
}

/// Reads rows back from a samples CSV (streaming) into a summary.
pub fn summarize_file(path: &Path) -> Result<SweepSummary> {
    let f = File::open(path).with_context(|| format!("cannot read `{}`", path.display()))?;
    let mut r = BufReader::new(f);
    let mut header = String::new();
    r.read_line(&mut header)?;
    let cols: Vec<String> = header.trim_end().split(',').map(String::from).collect();
    let col = |name: &str| cols.iter().position(|c| c == name);
    let (io, id, iw, irhs) = (col("outcome"), col("in_d"), col("in_w"), col("rhs_evals"));
    let io = io.ok_or_else(|| anyhow!("`{}` has no outcome column: not a samples file", path.display()))?;
    let mut s = SweepSummary {
        n: 0,
        outcomes: BTreeMap::new(),
        basin_fraction: 0.0,
        basin_wilson95: (0.0, 1.0),
        in_d: id.map(|_| 0),
        in_w: iw.map(|_| 0),
        counterexamples: vec![],
        n_counterexamples: 0,
        inconclusive: 0,
        mean_rhs_evals: 0.0,
        simulated_this_run: 0,
        wall_time_s: 0.0,
        traj_per_s: 0.0,
        threads: 0,
        version: env!("CARGO_PKG_VERSION").into(),
        scenario_hash: String::new(),
        refinement: None,
    };
    let mut rhs = 0f64;
    for line in r.lines() {
        let line = line?;
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != cols.len() {
            bail!("`{}`: a row has {} fields, the header {}", path.display(), f.len(), cols.len());
        }
        s.n += 1;
        *s.outcomes.entry(f[io].to_string()).or_default() += 1;
        let d = id.map(|i| f[i] == "true").unwrap_or(false);
        let w = iw.map(|i| f[i] == "true").unwrap_or(false);
        if d {
            *s.in_d.as_mut().unwrap() += 1;
        }
        if w {
            *s.in_w.as_mut().unwrap() += 1;
        }
        if (d || w) && f[io] == "timed_out" {
            s.inconclusive += 1;
        } else if (d || w) && f[io] != "converged" {
            s.n_counterexamples += 1;
            if s.counterexamples.len() < 1000 {
                s.counterexamples.push(f[0].parse().unwrap_or(0));
            }
        }
        if let Some(i) = irhs {
            rhs += f[i].parse::<f64>().unwrap_or(0.0);
        }
    }
    let k = s.outcomes.get("converged").copied().unwrap_or(0);
    s.basin_fraction = if s.n > 0 { k as f64 / s.n as f64 } else { 0.0 };
    s.basin_wilson95 = wilson_interval(k, s.n, Z95);
    s.mean_rhs_evals = if s.n > 0 { rhs / s.n as f64 } else { 0.0 };
    Ok(s)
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

/// Runs `nrfl sweep`.
pub fn sweep(file: &Path, set: &[String], args: SweepArgs) -> Result<SweepSummary> {
    let table = scenario::load_table(file, set)?;
    let name = file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let sw = Sweep::new(table, &name)?;
    let threads = args.threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    if threads == 0 {
        bail!("--threads must be at least 1");
    }
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().map_err(|e| anyhow!("thread pool: {e}"))?;
    if sw.spec.refine.is_some() && (args.resume || args.shard.is_some()) {
        bail!("--resume and --shard are not available with sweep.refine");
    }
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from(format!("{name}.samples.csv")));
    let range = match args.shard {
        Some((k, n)) => sw.shard_range(k, n),
        None => 0..sw.spec.n,
    };
    let header = sw.header();
    let n_fields = header.split(',').count();
    let side = sidecar(&out);
    let resolved = toml::to_string(&sw.base_table)?;
    let (start, mut writer) = if args.resume && out.exists() {
        let prev = std::fs::read_to_string(&side).unwrap_or_default();
        if !prev.is_empty() && fnv1a(prev.as_bytes()) != fnv1a(resolved.as_bytes()) {
            bail!("--resume: the scenario differs from the one `{}` was made with ({}); nothing was changed", out.display(), side.display());
        }
        let (next, valid) = scan_existing(&out, &header, &range, n_fields)?;
        let mut f = OpenOptions::new().write(true).open(&out)?;
        f.set_len(valid)?;
        f.seek(SeekFrom::End(0))?;
        (next, BufWriter::new(f))
    } else {
        if out.exists() && std::fs::metadata(&out)?.len() > 0 && !args.force {
            bail!("`{}` exists: pass --resume to complete it, or --force to overwrite it", out.display());
        }
        let mut f = BufWriter::new(File::create(&out).with_context(|| format!("cannot create `{}`", out.display()))?);
        writeln!(f, "{header}")?;
        f.flush()?;
        (range.start, f)
    };
    std::fs::write(&side, &resolved).with_context(|| format!("cannot write `{}`", side.display()))?;

    let t0 = Instant::now();
    let mut simulated = 0u64;
    let mut refinement = None;
    if let Some(levels) = sw.spec.refine {
        let (rows, info) = refine(&sw, levels, &pool, args.quiet, args.no_batch)?;
        for r in rows.values() {
            writeln!(writer, "{}", sw.line(r))?;
        }
        simulated = info.simulated;
        refinement = Some(info);
    } else {
        let pb = progress(range.end - start, args.quiet);
        // 64 samples per parallel task: enough to keep the batched lanes full.
        let run = |r: std::ops::Range<u64>| if args.no_batch { r.map(|i| sw.run_sample(i)).collect() } else { sw.run_batch(r) };
        run_ordered_batches(start..range.end, sw.spec.chunk, 64, &pool, run, |_, row| -> Result<()> {
            writeln!(writer, "{}", sw.line(&row))?;
            simulated += 1;
            if simulated % sw.spec.chunk.max(1) == 0 || start + simulated == range.end {
                // each finished chunk reaches the disk: an interrupted sweep loses no finished work
                writer.flush()?;
                pb.set_position(simulated);
            }
            Ok(())
        })?;
        pb.finish_and_clear();
    }
    writer.flush()?;
    drop(writer);
    let wall = t0.elapsed().as_secs_f64();
    let mut summary = summarize_file(&out)?;
    summary.simulated_this_run = simulated;
    summary.wall_time_s = wall;
    summary.traj_per_s = if wall > 0.0 { simulated as f64 / wall } else { 0.0 };
    summary.threads = threads;
    summary.scenario_hash = format!("{:016x}", sw.hash);
    summary.refinement = refinement;
    if let Some(p) = &args.summary {
        crate::output::write_json(p, &summary)?;
    }
    if let Some(p) = &args.map {
        crate::map::draw_map(p, &sw, &out, &summary)?;
    }
    Ok(summary)
}

fn class(r: &Row) -> bool {
    r.outcome == "converged"
}

/// Quadtree refinement on the fine grid: simulate the coarse lattice, then
/// halve every cell whose corners disagree (converged or not), `levels` times.
fn refine(sw: &Sweep, levels: u32, pool: &rayon::ThreadPool, quiet: bool, no_batch: bool) -> Result<(BTreeMap<u64, Row>, Refinement)> {
    let m = (sw.spec.n as f64).sqrt().round() as u64;
    let idx = |a: u64, b: u64| a + b * m;
    let mut rows: BTreeMap<u64, Row> = BTreeMap::new();
    let eval = |points: Vec<u64>, rows: &mut BTreeMap<u64, Row>| -> Result<()> {
        let todo: Vec<u64> = points.into_iter().filter(|p| !rows.contains_key(p)).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
        let pb = progress(todo.len() as u64, quiet);
        let mut done = Vec::with_capacity(todo.len());
        let batch = |r: std::ops::Range<u64>| {
            let ids = &todo[r.start as usize..r.end as usize];
            if no_batch { ids.iter().map(|&i| sw.run_sample(i)).collect() } else { sw.run_indices(ids) }
        };
        run_ordered_batches::<_, (), _, _>(0..todo.len() as u64, sw.spec.chunk, 64, pool, batch, |_, r| {
            done.push(r);
            pb.inc(1);
            Ok(())
        })
        .ok();
        pb.finish_and_clear();
        for r in done {
            rows.insert(r.index, r);
        }
        Ok(())
    };
    let mut step = 1u64 << levels;
    let mut coarse = Vec::new();
    for b in (0..m).step_by(step as usize) {
        for a in (0..m).step_by(step as usize) {
            coarse.push(idx(a, b));
        }
    }
    eval(coarse, &mut rows)?;
    // cells as (a, b) lower corners at the current step
    let mut cells: Vec<(u64, u64)> = Vec::new();
    for b in (0..m - 1).step_by(step as usize) {
        for a in (0..m - 1).step_by(step as usize) {
            cells.push((a, b));
        }
    }
    let mut area_converged = 0.0;
    let total_area = ((m - 1) * (m - 1)) as f64;
    loop {
        let corners = |a: u64, b: u64, s: u64| [idx(a, b), idx(a + s, b), idx(a, b + s), idx(a + s, b + s)];
        let mut split = Vec::new();
        for &(a, b) in &cells {
            let c = corners(a, b, step).map(|i| class(&rows[&i]));
            let k = c.iter().filter(|v| **v).count();
            if k == 0 || k == 4 || step == 1 {
                area_converged += (step * step) as f64 * k as f64 / 4.0;
            } else {
                split.push((a, b));
            }
        }
        if split.is_empty() || step == 1 {
            break;
        }
        let h = step / 2;
        let mut pts = Vec::new();
        let mut next = Vec::new();
        for &(a, b) in &split {
            for (da, db) in [(h, 0), (0, h), (h, h), (2 * h, h), (h, 2 * h)] {
                pts.push(idx(a + da, b + db));
            }
            for (da, db) in [(0, 0), (h, 0), (0, h), (h, h)] {
                next.push((a + da, b + db));
            }
        }
        eval(pts, &mut rows)?;
        cells = next;
        step = h;
    }
    let simulated = rows.len() as u64;
    Ok((rows, Refinement { levels, full_grid: sw.spec.n, simulated, basin_area_fraction: area_converged / total_area }))
}

/// `nrfl merge`: a k-way merge of sorted shard files into one, checking that
/// headers agree and no index repeats; written atomically.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<u64> {
    if inputs.is_empty() {
        bail!("merge: give at least one shard file");
    }
    let mut readers = Vec::new();
    let mut header: Option<String> = None;
    for p in inputs {
        let mut r = BufReader::new(File::open(p).with_context(|| format!("merge: cannot read `{}`", p.display()))?);
        let mut h = String::new();
        r.read_line(&mut h)?;
        if !h.ends_with('\n') || !h.starts_with("index,") {
            bail!("merge: `{}` is not a samples file (no header)", p.display());
        }
        match &header {
            None => header = Some(h.clone()),
            Some(h0) if *h0 != h => bail!("merge: `{}` has a different header from `{}`", p.display(), inputs[0].display()),
            _ => {}
        }
        readers.push((p.clone(), r.lines()));
    }
    let header = header.unwrap_or_default();
    let n_fields = header.trim_end().split(',').count();
    let mut heads: Vec<Option<(u64, String)>> = Vec::new();
    let next_of = |p: &Path, it: &mut std::io::Lines<BufReader<File>>| -> Result<Option<(u64, String)>> {
        match it.next() {
            None => Ok(None),
            Some(line) => {
                let line = line?;
                let f: Vec<&str> = line.split(',').collect();
                let idx = f[0].parse::<u64>().ok().filter(|_| f.len() == n_fields);
                match idx {
                    Some(i) => Ok(Some((i, line))),
                    None => bail!("merge: `{}` has a corrupt row `{}`", p.display(), line.chars().take(60).collect::<String>()),
                }
            }
        }
    };
    for (p, it) in readers.iter_mut() {
        heads.push(next_of(p, it)?);
    }
    let mut count = 0u64;
    let mut last: Option<u64> = None;
    crate::output::write_atomic(out, |w| {
        write!(w, "{header}")?;
        loop {
            let best = heads.iter().enumerate().filter_map(|(k, h)| h.as_ref().map(|(i, _)| (*i, k))).min();
            let Some((i, k)) = best else { break };
            if last.is_some_and(|l| i <= l) {
                bail!("merge: sample {i} appears twice or out of order (in `{}`)", readers[k].0.display());
            }
            let (_, line) = heads[k].take().unwrap();
            writeln!(w, "{line}")?;
            last = Some(i);
            count += 1;
            let (p, it) = &mut readers[k];
            heads[k] = next_of(p, it)?;
        }
        Ok(())
    })?;
    // the merged file replays like the shards
    if let Ok(s) = std::fs::read(sidecar(&inputs[0])) {
        std::fs::write(sidecar(out), s)?;
    }
    Ok(count)
}

/// `nrfl replay`: rebuilds sample `index` of a samples file from its sidecar.
pub fn replay_scenario(samples: &Path, index: u64) -> Result<Scenario> {
    let side = sidecar(samples);
    let text = std::fs::read_to_string(&side)
        .with_context(|| format!("replay: cannot read `{}` (written beside the samples by `nrfl sweep`)", side.display()))?;
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| anyhow!("replay: `{}`: {e}", side.display()))?;
    let sw = Sweep::new(table, "replay")?;
    if index >= sw.spec.n {
        bail!("replay: index {index} is outside the sweep (n = {})", sw.spec.n);
    }
    let values = sw.values(index);
    let mut s = match sw.scenario(index)? {
        Some(s) => s,
        None => scenario::build_unchecked(sw.base_table.clone(), "replay")?,
    };
    s.x0 = sw.x0(&s, &values);
    s.name = format!("{} sample {index}", sw.base.name);
    check_problem(&s.problem(), &s.sim).map_err(|e| anyhow!("{e}"))?;
    Ok(s)
}

impl Sweep {
    pub fn base(&self) -> &Scenario {
        &self.base
    }
    pub fn targets_are_states(&self) -> Vec<Option<usize>> {
        self.targets.iter().map(|t| if let Target::State(k) = t { Some(*k) } else { None }).collect()
    }
}
