//! A deterministic mutation fuzzer over every shipped scenario and every
//! command that reads one (simulate, check, sweep): each case deletes or
//! replaces one or two keys with hostile values, and the binary must answer
//! without a panic, within a time bound, with exit 0/1 and outputs free of
//! silent NaN, or exit 2 with one line naming what to fix.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Cases per run (seeded: the same every run); 320 cases take ~10-30 s on 2 cores.
const CASES: u64 = 320;
/// A case that runs longer than this is a hang (every run is bounded by
/// t_end <= 2 and max_steps <= 20000 below).
const TIME_LIMIT: Duration = Duration::from_secs(60);

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[(self.next() % v.len() as u64) as usize]
    }
}

fn hostile_values() -> Vec<toml::Value> {
    use toml::Value as V;
    vec![
        V::Float(0.0),
        V::Float(-1.0),
        V::Float(1e308),
        V::Float(-1e308),
        V::Float(1e-300),
        V::Float(f64::NAN),
        V::Float(f64::INFINITY),
        V::Integer(0),
        V::Integer(100_000_000_000),
        V::Integer(-3),
        V::String("abc".into()),
        V::Boolean(true),
        V::Array(vec![]),
        V::Array(vec![V::Float(0.0)]),
        V::Array(vec![V::Array(vec![V::Float(0.0)]), V::Array(vec![V::Float(0.0), V::Float(0.0)])]),
        V::Array(vec![V::Integer(0), V::Integer(0), V::Integer(0)]),
        V::Table(toml::Table::new()),
    ]
}

/// Every leaf key path of a table.
fn leaves(t: &toml::Table, prefix: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    for (k, v) in t {
        prefix.push(k.clone());
        match v {
            toml::Value::Table(sub) => leaves(sub, prefix, out),
            _ => out.push(prefix.clone()),
        }
        prefix.pop();
    }
}

fn set_path(t: &mut toml::Table, path: &[String], v: Option<toml::Value>) {
    let (last, parents) = path.split_last().unwrap();
    let mut cur = t;
    for p in parents {
        cur = match cur.get_mut(p).and_then(|v| v.as_table_mut()) {
            Some(c) => c,
            None => return,
        };
    }
    match v {
        Some(v) => {
            cur.insert(last.clone(), v);
        }
        None => {
            cur.remove(last);
        }
    }
}

fn bound_runs(t: &mut toml::Table) {
    let sim = t.entry("sim").or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let Some(sim) = sim.as_table_mut() {
        let t_end = sim.get("t_end").and_then(|v| v.as_float()).unwrap_or(2.0);
        if !(t_end.is_finite() && t_end <= 2.0) || t_end <= 0.0 {
            sim.insert("t_end".into(), toml::Value::Float(2.0));
        }
        sim.insert("max_steps".into(), toml::Value::Integer(20_000));
    }
}

fn scenarios() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios");
    let mut v: Vec<PathBuf> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|e| e == "toml")).collect();
    v.sort();
    v
}

fn run(cmd: &mut Command) -> (Option<i32>, String, Duration) {
    let t0 = Instant::now();
    let mut child = cmd.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            use std::io::Read;
            child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
            return (status.code(), err, t0.elapsed());
        }
        if t0.elapsed() > TIME_LIMIT {
            let _ = child.kill();
            return (None, "timed out".into(), t0.elapsed());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn mutated_scenarios_never_panic_hang_or_write_silent_nan() {
    let files = scenarios();
    assert!(files.len() >= 10, "the shipped scenarios: {files:?}");
    let dir = std::env::temp_dir().join(format!("nrfl-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let values = hostile_values();
    let failures = std::sync::Mutex::new(Vec::new());
    let next = std::sync::atomic::AtomicU64::new(0);
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                loop {
                    let case = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if case >= CASES {
                        break;
                    }
                    let mut rng = Rng(0x9E37_79B9_7F4A_7C15 ^ (case + 1).wrapping_mul(0x2545_F491_4F6C_DD1D));
                    let command = *rng.pick(&["simulate", "simulate", "check", "sweep"]);
                    // sweeps from the scenarios that have a [sweep] table
                    let pool: Vec<PathBuf> = if command == "sweep" {
                        files.iter().filter(|f| std::fs::read_to_string(f).unwrap().contains("[sweep]")).cloned().collect()
                    } else {
                        files.clone()
                    };
                    let file = rng.pick(&pool).clone();
                    let mut table: toml::Table = std::fs::read_to_string(&file).unwrap().parse().unwrap();
                    let mut paths = Vec::new();
                    leaves(&table, &mut Vec::new(), &mut paths);
                    let mut what = Vec::new();
                    for _ in 0..1 + rng.next() % 2 {
                        let path = rng.pick(&paths).clone();
                        if rng.next().is_multiple_of(4) {
                            what.push(format!("delete {}", path.join(".")));
                            set_path(&mut table, &path, None);
                        } else {
                            let v = rng.pick(&values).clone();
                            what.push(format!("{} = {v}", path.join(".")));
                            set_path(&mut table, &path, Some(v));
                        }
                    }
                    bound_runs(&mut table);
                    if command == "sweep"
                        && let Some(sw) = table.get_mut("sweep").and_then(|v| v.as_table_mut())
                    {
                        // small: grids of 1 or 2 axes stay grids
                        let n = sw.get("n").and_then(|v| v.as_integer()).unwrap_or(16);
                        if n > 16 {
                            sw.insert("n".into(), toml::Value::Integer(16));
                        }
                    }
                    let scen = dir.join(format!("case{case}.toml"));
                    std::fs::write(&scen, toml::to_string(&table).unwrap_or_default()).unwrap();
                    let (csv, json) = (dir.join(format!("case{case}.csv")), dir.join(format!("case{case}.json")));
                    let mut cmd = Command::new(env!("CARGO_BIN_EXE_nrfl"));
                    cmd.arg(command).arg(&scen);
                    match command {
                        "simulate" => {
                            cmd.arg("--out").arg(&csv).arg("--summary").arg(&json);
                        }
                        "sweep" => {
                            cmd.args(["--quiet", "--threads", "1", "--force", "--out"]).arg(&csv).arg("--summary").arg(&json);
                        }
                        _ => {}
                    }
                    let (code, err, took) = run(&mut cmd);
                    let label = format!("case {case} ({command} {} with {what:?})", file.file_name().unwrap().to_string_lossy());
                    let fail = |m: String| failures.lock().unwrap().push(format!("{label}: {m}"));
                    match code {
                        None => fail(format!("no exit after {took:?}")),
                        Some(c) if err.contains("panicked") || !(0..=2).contains(&c) => fail(format!("exit {c:?}: {err}")),
                        Some(2) => {
                            if err.trim_end().lines().count() != 1 || !err.starts_with("error: ") {
                                fail(format!("not one error line: {err}"));
                            }
                        }
                        Some(_) => {
                            // CSV fields: never NaN or infinite (undefined entries are written empty)
                            if let Ok(text) = std::fs::read_to_string(&csv)
                                && let Some(l) = text.lines().find(|l| l.split(',').any(|f| matches!(f, "NaN" | "inf" | "-inf")))
                            {
                                fail(format!("`{}` holds NaN or inf: {l}", csv.display()));
                            }
                        }
                    }
                }
            });
        }
    });
    let failures = failures.into_inner().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(failures.is_empty(), "{} of {CASES} cases failed:\n{}", failures.len(), failures.join("\n"));
}
