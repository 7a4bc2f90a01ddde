//! `nrfl sweep`, `merge`, `replay` end to end: byte-identical results for any
//! thread count and shard split, resume after kill -9, certificates against
//! simulation, bad input refused without touching existing files.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn nrfl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nrfl"))
}

fn bench() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/bench-chained.toml")
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nrfl-sweep-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn sweep(out: &Path, extra: &[&str]) -> Output {
    let mut c = nrfl();
    // a short horizon keeps debug-build tests quick; the benchmark box is inside W
    c.arg("sweep").arg(bench()).args(["--quiet", "--set", "sim.t_end=4", "--out", out.to_str().unwrap()]);
    c.args(extra);
    c.output().unwrap()
}

fn ok(o: &Output) {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn thread_count_and_shards_give_identical_bytes() {
    let d = tmpdir("inv");
    let one = d.join("one.csv");
    ok(&sweep(&one, &["--set", "sweep.n=240", "--set", "sweep.chunk=32", "--threads", "1"]));
    let two = d.join("two.csv");
    ok(&sweep(&two, &["--set", "sweep.n=240", "--set", "sweep.chunk=7", "--threads", "2"]));
    let a = std::fs::read(&one).unwrap();
    assert_eq!(a, std::fs::read(&two).unwrap(), "threads 1 vs 2");
    assert_eq!(a.iter().filter(|&&b| b == b'\n').count(), 241);
    // Lanes or one sample at a time: the same bytes (chunk 7 splits lane groups oddly).
    let scalar = d.join("scalar.csv");
    ok(&sweep(&scalar, &["--set", "sweep.n=240", "--set", "sweep.chunk=7", "--threads", "2", "--no-batch"]));
    assert_eq!(a, std::fs::read(&scalar).unwrap(), "batched vs --no-batch");
    // The same for DOP853, which has its own batched path.
    let dop = ["--set", "sweep.n=240", "--set", "sweep.chunk=7", "--threads", "2", "--set", "sim.method=dop853"];
    let dop_batched = d.join("dop853.csv");
    ok(&sweep(&dop_batched, &dop));
    let dop_scalar = d.join("dop853-scalar.csv");
    ok(&sweep(&dop_scalar, &dop.iter().copied().chain(["--no-batch"]).collect::<Vec<_>>()));
    let b = std::fs::read(&dop_batched).unwrap();
    assert_eq!(b.iter().filter(|&&c| c == b'\n').count(), 241);
    assert_ne!(a, b, "sim.method=dop853 took no effect");
    assert_eq!(b, std::fs::read(&dop_scalar).unwrap(), "dop853: batched vs --no-batch");
    let mut shards = Vec::new();
    for k in 1..=3 {
        let p = d.join(format!("s{k}.csv"));
        ok(&sweep(&p, &["--set", "sweep.n=240", "--shard", &format!("{k}/3"), "--threads", "2"]));
        shards.push(p);
    }
    let merged = d.join("merged.csv");
    // merge in a shuffled order: the result is sorted by index
    let o = nrfl().arg("merge").args([&shards[2], &shards[0], &shards[1]]).arg("--out").arg(&merged).output().unwrap();
    ok(&o);
    assert_eq!(a, std::fs::read(&merged).unwrap(), "merged shards vs single run");
    // the last shard left out: the sidecar's n says samples are missing
    let short = d.join("short.csv");
    let o = nrfl().arg("merge").args([&shards[0], &shards[1]]).arg("--out").arg(&short).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("160..240 are missing"), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!short.exists());
}

#[test]
fn resume_after_kill_completes_the_file_exactly() {
    let d = tmpdir("resume");
    let full = d.join("full.csv");
    let args = ["--set", "sweep.n=6000", "--set", "sweep.chunk=40", "--threads", "2"];
    ok(&sweep(&full, &args));
    let part = d.join("part.csv");
    let mut c = nrfl();
    c.arg("sweep").arg(bench()).args(["--quiet", "--set", "sim.t_end=4", "--out", part.to_str().unwrap()]).args(args);
    let mut child = c.spawn().unwrap();
    let t0 = Instant::now();
    loop {
        let lines = std::fs::read(&part).map(|b| b.iter().filter(|&&x| x == b'\n').count()).unwrap_or(0);
        if lines > 200 || t0.elapsed() > Duration::from_secs(60) {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let before = std::fs::read(&part).unwrap();
    assert!(before.len() < std::fs::read(&full).unwrap().len(), "the sweep finished before the kill");
    // a torn last line, as a kill in the middle of a write leaves it
    std::fs::write(&part, [before.as_slice(), b"4711,5.5,-2.2"].concat()).unwrap();
    ok(&sweep(&part, &["--resume"].iter().copied().chain(args).collect::<Vec<_>>()));
    assert_eq!(std::fs::read(&full).unwrap(), std::fs::read(&part).unwrap());
}

/// The job-array line of README.md carries `--resume` so that a scheduler may
/// rerun (requeue) a task at any point: on a missing shard file it is a plain
/// run, on a finished one it changes nothing, and a file of another sweep it
/// refuses untouched.
#[test]
fn resume_line_is_safe_to_rerun_on_a_missing_or_finished_shard() {
    let d = tmpdir("rerun");
    let args = ["--set", "sweep.n=96", "--shard", "2/3", "--threads", "2"];
    let plain = d.join("plain.csv");
    ok(&sweep(&plain, &args));
    let with_resume: Vec<&str> = ["--resume"].iter().copied().chain(args).collect();
    let shard = d.join("shard.csv");
    ok(&sweep(&shard, &with_resume));
    let bytes = std::fs::read(&plain).unwrap();
    assert_eq!(bytes, std::fs::read(&shard).unwrap(), "--resume on a missing file vs a plain run");
    assert_eq!(bytes.iter().filter(|&&b| b == b'\n').count(), 33, "header + 32 rows of shard 2/3 of 96");
    ok(&sweep(&shard, &with_resume));
    assert_eq!(bytes, std::fs::read(&shard).unwrap(), "--resume on a finished shard changed it");
    // another sweep (a longer horizon): refused, the file left as it was
    let other: Vec<&str> = with_resume.iter().copied().chain(["--set", "sim.t_end=5"]).collect();
    let o = sweep(&shard, &other);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--resume") && !err.contains("panicked"), "{err}");
    assert_eq!(bytes, std::fs::read(&shard).unwrap(), "a refused --resume touched the file");
}

/// The benchmark box lies inside W: every sample converges under (25), and the
/// analytic certificate says so for every sample.
#[test]
fn no_sample_in_w_fails_on_the_benchmark_box() {
    let d = tmpdir("cert");
    let out = d.join("c.csv");
    let summary = d.join("c.json");
    let mut c = nrfl();
    c.arg("sweep").arg(bench()).args(["--quiet", "--out", out.to_str().unwrap(), "--summary", summary.to_str().unwrap()]);
    c.args(["--set", "sweep.n=200", "--set", "sim.t_end=40", "--set", "sim.converge_tol=1e-3", "--set", "sweep.sampler=lhs"]);
    ok(&c.output().unwrap());
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["n"], 200);
    assert_eq!(s["in_w"], 200);
    assert_eq!(s["n_counterexamples"], 0, "{s}");
    assert_eq!(s["outcomes"]["converged"], 200);
    for key in
        ["basin_fraction", "basin_wilson95", "in_d", "counterexamples", "wall_time_s", "traj_per_s", "threads", "version", "scenario_hash"]
    {
        assert!(s.get(key).is_some(), "summary lacks {key}");
    }
}

#[test]
fn replay_reproduces_a_sample() {
    let d = tmpdir("replay");
    let out = d.join("r.csv");
    ok(&sweep(&out, &["--set", "sweep.n=50"]));
    let text = std::fs::read_to_string(&out).unwrap();
    let row: Vec<&str> = text.lines().nth(18).unwrap().split(',').collect(); // sample 17
    let traj = d.join("t.csv");
    let js = d.join("t.json");
    let o = nrfl().arg("replay").arg(&out).arg("17").arg("--out").arg(&traj).arg("--summary").arg(&js).output().unwrap();
    ok(&o);
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&js).unwrap()).unwrap();
    assert_eq!(s["outcome"], row[7]);
    let x0: Vec<f64> = s["initial_state"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let sampled: Vec<f64> = row[1..7].iter().map(|v| v.parse().unwrap()).collect();
    assert_eq!(x0, sampled);
    assert_eq!(s["final_norm"].as_f64().unwrap().to_string(), row[11]);
    assert!(std::fs::read_to_string(&traj).unwrap().lines().count() > 10);
}

/// Refining a 2-D grid near the basin boundary needs far fewer simulations and
/// gives the same basin estimate as the full grid.
#[test]
fn refinement_estimates_the_basin_with_fewer_simulations() {
    let d = tmpdir("refine");
    let scen = d.join("slice.toml");
    std::fs::write(
        &scen,
        r#"
[plant]
type = "chained"
[controller]
type = "chained-linearizing"
[initial]
x = [0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
[sim]
t_end = 30.0
converge_tol = 1e-3
rtol = 1e-7
atol = 1e-10
[sweep]
n = 1089
sampler = "grid"
vary = ["x1", "x2"]
lower = [0.0, -10.0]
upper = [40.0, 0.0]
"#,
    )
    .unwrap();
    let full = d.join("full.csv");
    let fj = d.join("full.json");
    ok(&nrfl().arg("sweep").arg(&scen).args(["--quiet", "--out"]).arg(&full).arg("--summary").arg(&fj).output().unwrap());
    let refined = d.join("ref.csv");
    let rj = d.join("ref.json");
    let o = nrfl()
        .arg("sweep")
        .arg(&scen)
        .args(["--quiet", "--set", "sweep.refine=3", "--out"])
        .arg(&refined)
        .arg("--summary")
        .arg(&rj)
        .output()
        .unwrap();
    ok(&o);
    let f: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&fj).unwrap()).unwrap();
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&rj).unwrap()).unwrap();
    let sims = r["refinement"]["simulated"].as_u64().unwrap();
    assert!(sims < 1089 / 2, "refinement used {sims} of 1089");
    let (bf, ba) = (f["basin_fraction"].as_f64().unwrap(), r["refinement"]["basin_area_fraction"].as_f64().unwrap());
    assert!(bf > 0.05 && bf < 0.95, "the slice should cut the boundary: {bf}");
    // grid fraction counts points, the refined estimate cell areas: both O(1/33) resolution
    assert!((bf - ba).abs() < 0.05, "full grid {bf} vs refined {ba}");
    // every refined point agrees with the full grid at the same index
    let full_rows: std::collections::HashMap<String, String> = std::fs::read_to_string(&full)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| (l.split(',').next().unwrap().to_string(), l.to_string()))
        .collect();
    for l in std::fs::read_to_string(&refined).unwrap().lines().skip(1) {
        assert_eq!(full_rows[l.split(',').next().unwrap()], l);
    }
    // the scattered refinement samples run in lanes too: the same bytes one at a time
    let scalar = d.join("ref-scalar.csv");
    ok(&nrfl().arg("sweep").arg(&scen).args(["--quiet", "--no-batch", "--set", "sweep.refine=3", "--out"]).arg(&scalar).output().unwrap());
    assert_eq!(std::fs::read(&refined).unwrap(), std::fs::read(&scalar).unwrap(), "refined: batched vs --no-batch");
}

#[test]
fn bad_sweep_input_is_refused_and_nothing_is_overwritten() {
    let d = tmpdir("bad");
    let existing = d.join("keep.csv");
    std::fs::write(&existing, "index,x1\ngarbage\n").unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--set", "sweep.lower=[6,0,0,0,0,0]", "--set", "sweep.upper=[5,1,1,1,1,1]"], "sweep.lower[0]"),
        (vec!["--set", "sweep.n=0"], "sweep.n"),
        // a wrong type names the dotted key
        (vec!["--set", "sweep.chunk=1e12"], "`sweep.chunk`: invalid type"),
        (vec!["--set", "sweep.vary=[\"x9\",\"x2\",\"x3\",\"x4\",\"x5\",\"x6\"]"], "x9"),
        (vec!["--shard", "3/2"], "--shard"),
        (vec!["--shard", "x"], "--shard"),
        (vec!["--set", "sweep.sampler=grid"], "grid"),
        (vec!["--resume"], "--resume"),
        (vec![], "exists"),
    ];
    for (args, expect) in cases {
        let o = sweep(&existing, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(expect) && !err.contains("panicked"), "{args:?}: `{err}` lacks `{expect}`");
        assert_eq!(std::fs::read_to_string(&existing).unwrap(), "index,x1\ngarbage\n", "{args:?} touched the file");
    }
    let out = d.join("m.csv");
    let o = nrfl().arg("merge").arg(&existing).arg("--out").arg(&out).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists(), "merge of a corrupt file wrote output");
}

/// Boxes at the edge of f64: a box wider than the largest f64 is sampled
/// without overflow (every start is a finite number, so the rows say
/// `left_domain`, not `invalid`), its map is refused before anything is
/// written, and a box of numerically zero width is drawn. Each command must
/// end: plotters' tick search loops on an infinite range.
#[test]
fn boxes_at_the_edge_of_f64_are_sampled_and_mapped_or_refused() {
    let d = tmpdir("edge");
    let slice = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/chained-slice.toml");
    let run = |out: &Path, map: Option<&Path>, lower: &str, upper: &str| {
        let mut c = nrfl();
        c.arg("sweep").arg(&slice).args(["--quiet", "--set", "sweep.n=9", "--set", "sim.t_end=1"]);
        c.args(["--set", &format!("sweep.lower={lower}"), "--set", &format!("sweep.upper={upper}"), "--out", out.to_str().unwrap()]);
        if let Some(m) = map {
            c.arg("--map").arg(m);
        }
        c.output().unwrap()
    };
    let wide = d.join("wide.csv");
    ok(&run(&wide, None, "[-1e308,-1e308]", "[1e308,1e308]"));
    let text = std::fs::read_to_string(&wide).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(rows.len(), 9);
    let start = |r: &str| -> (f64, f64) {
        let f: Vec<&str> = r.split(',').collect();
        (f[1].parse().unwrap(), f[2].parse().unwrap())
    };
    // the grid (x1 fastest): corners are the bounds, the middle point exactly 0
    assert_eq!(start(rows[0]), (-1e308, -1e308));
    assert_eq!(start(rows[4]), (0.0, 0.0));
    assert_eq!(start(rows[8]), (1e308, 1e308));
    assert!(rows.iter().all(|r| !r.contains("invalid")), "{text}");

    let (out, map) = (d.join("m.csv"), d.join("m.png"));
    let o = run(&out, Some(&map), "[-1e308,-1e308]", "[1e308,1e308]");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--map") && err.contains("x1"), "{err}");
    assert!(!out.exists() && !map.exists(), "refused before running");

    ok(&run(&out, Some(&map), "[-1e307,-1e-308]", "[1e307,1e-308]"));
    assert!(std::fs::metadata(&map).unwrap().len() > 1000);
}

/// A parameter sweep (every sample its own robot and controller, sharing lanes
/// as a family of models, `nrfl_sim::batch::simulate_family`) writes the same
/// bytes batched (2 threads, chunks of 11) as `--no-batch` on one thread.
#[test]
fn parameter_sweep_bytes_do_not_depend_on_batching() {
    let d = tmpdir("family");
    let scen = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/flexjoint2-stiffness.toml");
    let run = |out: &Path, extra: &[&str]| {
        let mut c = nrfl();
        c.arg("sweep").arg(&scen).args(["--quiet", "--set", "sweep.n=27", "--set", "sim.t_end=1.5", "--set", "sweep.chunk=11", "--out"]);
        c.arg(out).args(extra);
        ok(&c.output().unwrap());
        std::fs::read(out).unwrap()
    };
    let batched = run(&d.join("b.csv"), &["--threads", "2"]);
    let scalar = run(&d.join("s.csv"), &["--threads", "1", "--no-batch"]);
    assert_eq!(batched.iter().filter(|&&b| b == b'\n').count(), 28);
    assert_eq!(batched, scalar, "parameter sweep: batched vs --no-batch");
}
