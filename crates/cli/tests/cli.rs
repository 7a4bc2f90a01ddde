//! The `nrfl` binary end to end: outputs as documented, bad input refused
//! with a one-line error naming the key, never a panic.

use std::path::{Path, PathBuf};
use std::process::Command;

fn nrfl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nrfl"))
}

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios").join(name)
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nrfl-cli-test-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn simulate_writes_trajectory_summary_and_plot() {
    let d = tmpdir("sim");
    let (csv, json, png) = (d.join("t.csv"), d.join("s.json"), d.join("p.png"));
    let out = nrfl()
        .arg("simulate")
        .arg(scenario("ppr-switching.toml"))
        .args(["--out", csv.to_str().unwrap(), "--summary", json.to_str().unwrap(), "--plot", png.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let header = text.lines().next().unwrap();
    assert_eq!(header, "t,q1,q2,q3,dq1,dq2,dq3,Fx,Fy,x1,x2,x3,x4,x5,x6,z1,z2,z3,z4,z5,z6,mode");
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in ["outcome", "t_final", "switches", "final_state", "max_abs_input"] {
        assert!(s.get(key).is_some(), "summary lacks {key}");
    }
    assert_eq!(s["outcome"], "converged");
    assert!(s["switches"].as_u64().unwrap() <= 4);
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
}

#[test]
fn overrides_reach_every_table() {
    let out = nrfl()
        .arg("simulate")
        .arg(scenario("ppr-switching.toml"))
        .args(["--set", "initial.q=[5,0,0.785398]", "--set", "plant.d3=0.5", "--set", "controller.lambda=2", "--set", "sim.t_end=3"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("horizon at t = 3.0000"), "{stdout}");
}

#[test]
fn figures_for_paper_001() {
    let d = tmpdir("fig");
    let out = nrfl().args(["figures", "--paper", "001", "--out", d.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in
        ["fig1_coordinates", "fig2_velocities", "fig3_forces", "fig1b_coordinates", "fig4_coordinates", "fig5_velocities", "fig6_forces"]
    {
        assert!(std::fs::metadata(d.join(format!("{f}.png"))).unwrap().len() > 10_000, "{f}");
    }
}

#[test]
fn figures_for_paper_002() {
    let d = tmpdir("fig002");
    let out = nrfl().args(["figures", "--paper", "002", "--out", d.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for f in ["fig1_link_positions", "fig2_velocities", "fig3_torques"] {
        assert!(std::fs::metadata(d.join(format!("{f}.png"))).unwrap().len() > 10_000, "{f}");
    }
    // a second run into the same folder replaces nothing without --force
    let again = nrfl().args(["figures", "--paper", "002", "--out", d.to_str().unwrap()]).output().unwrap();
    assert_eq!(again.status.code(), Some(2), "{}", String::from_utf8_lossy(&again.stderr));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    let summary = std::fs::read_to_string(d.join("flexjoint2-backstepping.summary.json")).unwrap();
    assert!(
        summary.contains("\"outcome\": \"converged\"") || summary.contains("\"outcome\":\"converged\""),
        "the robot reaches q_e: {summary}"
    );
}

/// Each bad input: exit code 2, one line on stderr naming what to fix, no panic.
#[test]
fn bad_input_gets_a_one_line_error() {
    let d = tmpdir("bad");
    let malformed = d.join("bad.toml");
    std::fs::write(&malformed, "plant = [").unwrap();
    let ppr = scenario("ppr-in-d.toml");
    let ch = scenario("chained-in-d.toml");
    let cases: Vec<(PathBuf, Vec<&str>, &str)> = vec![
        (d.join("missing.toml"), vec![], "cannot read"),
        (malformed, vec![], "not valid TOML"),
        (ppr.clone(), vec!["plant.type=foo"], "plant.type"),
        (ppr.clone(), vec!["controller.type=bar"], "controller.type"),
        (ppr.clone(), vec!["initial.q=[1,2]"], "initial.q"),
        (ppr.clone(), vec!["plant.m1=-1"], "plant.m1"),
        (ppr.clone(), vec!["plant.d3=nan"], "plant.d3"),
        (ppr.clone(), vec!["plant.foo=1"], "foo"),
        (ppr.clone(), vec!["controller.lambda=-1"], "controller.lambda"),
        (ppr.clone(), vec!["controller.poles=[[1,0],[-1,0],[-1,0],[-1,0],[-1,0],[-1,0]]"], "controller.poles"),
        (ppr.clone(), vec!["controller.poles=[[-1,1],[-1,0],[-1,0],[-1,0],[-1,0],[-1,0]]"], "controller.poles"),
        (ppr.clone(), vec!["initial.q=[1,2,1.5707963267948966]"], "singular"),
        (ppr.clone(), vec!["sim.rtol=0"], "sim.rtol"),
        (ppr.clone(), vec!["sim.method=rk45"], "sim.method"),
        (ppr.clone(), vec!["plant=3"], "plant"),
        (ppr.clone(), vec!["nokey"], "KEY=VALUE"),
        (ch.clone(), vec!["initial.x=[1,0,0,0,0,0]"], "singular surface x5 = 0"),
        (ch.clone(), vec!["initial.x=[1,0,0,0,inf,0]"], "initial.x[4]"),
        (ch.clone(), vec!["plant.orders=[2,2]"], "plant.orders"),
        (ch.clone(), vec!["initial.x=[1,0,0,0,1]"], "initial.x"),
        (ch.clone(), vec!["controller.type=chained-switching", "controller.eta=1"], "controller.eta"),
        (ch.clone(), vec!["sim.output_dt=1e-300"], "sim.output_dt"),
        (ch.clone(), vec!["sim.converge_rel=2"], "sim.converge_rel"),
        (ch.clone(), vec!["controller.lambda=1e400"], "controller.lambda"),
        (ch.clone(), vec!["plant.a.a.a.a.a.a.a.a.a.a.a=1"], "levels"),
        // a wrong type inside a tagged table names the field, not only the table
        (ppr.clone(), vec!["plant.d3=\"abc\""], "`plant.d3`: invalid type"),
        (ppr.clone(), vec!["controller.lambda=[1]"], "`controller.lambda`: invalid type"),
        (ppr.clone(), vec!["controller.model.d3=\"abc\""], "`controller.model.d3`: invalid type"),
        (ppr.clone(), vec!["controller.model.d3=0"], "`controller.model.d3`"),
    ];
    for (file, sets, expect) in cases {
        let mut cmd = nrfl();
        cmd.arg("simulate").arg(&file);
        for s in &sets {
            cmd.args(["--set", s]);
        }
        let out = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{sets:?}: {err}");
        assert!(!err.contains("panicked"), "{sets:?} panicked: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{sets:?}: not one line: {err}");
        assert!(err.contains(expect), "{sets:?}: `{err}` lacks `{expect}`");
    }
}

/// Outputs never replace inputs, and bad output paths fail before anything runs.
#[test]
fn outputs_never_replace_inputs() {
    let d = tmpdir("outputs");
    let scen = d.join("s.toml");
    std::fs::copy(scenario("chained-in-d.toml"), &scen).unwrap();
    let before = std::fs::read(&scen).unwrap();
    for args in [
        vec!["--out", "S"],
        vec!["--summary", "S"],
        vec!["--out", "X/none/t.csv"],
        vec!["--out", "D"],
        vec!["--out", "A.csv", "--summary", "A.csv"],
    ] {
        let args: Vec<String> = args
            .iter()
            .map(|a| match *a {
                "S" => scen.display().to_string(),
                "D" => d.display().to_string(),
                "A.csv" => d.join("a.csv").display().to_string(),
                other => other.replace('X', &d.display().to_string()),
            })
            .collect();
        let out = nrfl().arg("simulate").arg(&scen).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(!d.join("a.csv").exists(), "{args:?}: nothing is written");
    }
    assert_eq!(std::fs::read(&scen).unwrap(), before, "the scenario is untouched");
    // an existing output is replaced only with --force
    let t = d.join("t.csv");
    let run = |force: bool| {
        let mut c = nrfl();
        c.arg("simulate").arg(&scen).arg("--out").arg(&t).args(["--set", "sim.t_end=1"]);
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    assert!(run(false).status.success());
    let second = run(false);
    assert_eq!(second.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&second.stderr).contains("exists: pass --force"), "{}", String::from_utf8_lossy(&second.stderr));
    assert!(run(true).status.success());
    // a sweep whose summary would land on its own samples file
    let csv = d.join("rows.csv");
    let out = nrfl()
        .args(["sweep", scenario("chained-slice.toml").to_str().unwrap(), "--set", "sweep.n=9", "--quiet", "--out"])
        .arg(&csv)
        .arg("--summary")
        .arg(&csv)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(!csv.exists());
    // bad [sim] settings, refinement levels, thread counts and dotted keys fail before the sweep runs
    for (set, expect) in [("sim.rtol=0", "sim.rtol"), ("sweep.refine=31", "sweep.refine"), ("sweep.chunk=0", "sweep.chunk")] {
        let out = nrfl()
            .args(["sweep", scenario("chained-slice.toml").to_str().unwrap(), "--set", set, "--quiet", "--out"])
            .arg(&csv)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(expect) && !csv.exists(), "{set}: {err}");
    }
    let out = nrfl()
        .args(["sweep", scenario("chained-slice.toml").to_str().unwrap(), "--threads", "100000", "--quiet", "--out"])
        .arg(&csv)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = nrfl()
        .args([
            "sweep",
            scenario("chained-slice.toml").to_str().unwrap(),
            "--set",
            "sweep.vary=[\"controller.lamda\",\"x2\"]",
            "--quiet",
            "--out",
        ])
        .arg(&csv)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.code() == Some(2) && err.contains("controller.lamda"), "a typo in a dotted key is refused: {err}");
}

/// `nrfl check`: 0 when every assumption holds, 1 with the failing one named, 2 for bad input.
#[test]
fn check_reports_assumptions_with_exit_codes() {
    let ok = nrfl().arg("check").arg(scenario("flexjoint2-backstepping.toml")).output().unwrap();
    assert_eq!(ok.status.code(), Some(0), "{}", String::from_utf8_lossy(&ok.stdout));
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(text.contains("m >= n") && text.contains("positive definite") && !text.contains("FAILS"), "{text}");
    let bad = nrfl().arg("check").arg(scenario("ppr-in-d.toml")).args(["--set", "plant.m1=-1"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(1));
    let text = String::from_utf8_lossy(&bad.stdout);
    assert!(text.contains("FAILS parameters") && text.contains("plant.m1"), "{text}");
    let wrong = nrfl().arg("check").arg(scenario("chained-in-d.toml")).args(["--set", "plant.orders=[1,1,1,1]"]).output().unwrap();
    assert_eq!(wrong.status.code(), Some(1), "the (16) controller refuses a 4-chain plant");
    let missing = nrfl().args(["check", "nope.toml"]).output().unwrap();
    assert_eq!(missing.status.code(), Some(2));
}

#[test]
fn figures_for_paper_000() {
    let d = tmpdir("fig000");
    let out = nrfl().args(["figures", "--paper", "000", "--out", d.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("converged"));
    assert!(std::fs::metadata(d.join("fig_seed000_linearizing.png")).unwrap().len() > 10_000);
}

/// `sweep --dry-run` checks, times a few samples and estimates the duration,
/// writing nothing; a start beyond the domain is refused by `simulate`.
#[test]
fn dry_run_estimates_and_writes_nothing() {
    let d = tmpdir("dry");
    let out = nrfl()
        .current_dir(&d)
        .args(["sweep", scenario("chained-slice.toml").to_str().unwrap(), "--dry-run", "--set", "sweep.n=1000000000000"])
        .output()
        .unwrap();
    // a 10^6 x 10^6 grid: the estimate says how long, in days
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("days"), "{text}{}", String::from_utf8_lossy(&out.stderr));
    let out = nrfl().current_dir(&d).args(["sweep", scenario("chained-slice.toml").to_str().unwrap(), "--dry-run"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("dry run: 25921 samples") && text.contains("nothing written"), "{text}");
    // and how the samples will run: on lanes (one model, or a family), or one at a time and why
    assert!(text.contains("runs on SIMD lanes") && text.contains("one model"), "{text}");
    for (file, set, says) in [
        (
            "flexjoint2-stiffness.toml",
            "sim.t_end=1.0",
            "a family of models, each lane its own law and plant traced into one closed-loop tape",
        ),
        ("chained-slice.toml", "controller.type=\"chained-switching\"", "one sample at a time: the controller switches"),
        ("chained-slice.toml", "sim.method=\"rk4\"", "`sim.method = rk4` has no batched path"),
    ] {
        let out = nrfl().current_dir(&d).args(["sweep", scenario(file).to_str().unwrap(), "--dry-run", "--set", set]).output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success() && text.contains(says), "{file} {set}: {text}{}", String::from_utf8_lossy(&out.stderr));
    }
    assert_eq!(std::fs::read_dir(&d).unwrap().count(), 0, "no file written");
    let far = nrfl().arg("simulate").arg(scenario("chained-in-d.toml")).args(["--set", "initial.x=[1e155,0,0,0,1,0]"]).output().unwrap();
    let err = String::from_utf8_lossy(&far.stderr);
    assert!(far.status.code() == Some(2) && err.contains("domain"), "{err}");
}

/// `nrfl list` names every type, `nrfl list TYPE` its keys, `nrfl new TYPE`
/// writes a scenario that `simulate` runs; usage errors are one line too.
#[test]
fn list_and_new_answer_what_to_write() {
    let out = nrfl().arg("list").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for t in ["ppr", "flexjoint2", "chained-switching", "triangular-backstepping"] {
        assert!(text.contains(t), "{t} missing from `nrfl list`:\n{text}");
    }
    let out = nrfl().args(["list", "ppr"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("I3") && text.contains("kg m^2") && text.contains("(30)"), "{text}");
    let d = tmpdir("new");
    let file = d.join("ho.toml");
    assert!(nrfl().args(["new", "chained-high-order", "--out"]).arg(&file).status().unwrap().success());
    let again = nrfl().args(["new", "chained-high-order", "--out"]).arg(&file).output().unwrap();
    assert_eq!(again.status.code(), Some(2), "no overwrite without --force");
    let run = nrfl().arg("simulate").arg(&file).args(["--set", "sim.t_end=1"]).output().unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    for args in [vec!["list", "nope"], vec!["new", "nope"], vec!["simulate"], vec!["sweep", "x.toml", "--thread", "2"]] {
        let o = nrfl().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("error: "), "{args:?}: {err}");
    }
}

/// Decodes a GIF: (width, height, frames as RGBA buffers, delays in 1/100 s).
fn decode_gif(path: &Path) -> (u16, u16, Vec<Vec<u8>>, Vec<u16>) {
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut d = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
    let (w, h) = (d.width(), d.height());
    let (mut frames, mut delays) = (Vec::new(), Vec::new());
    while let Some(f) = d.read_next_frame().unwrap() {
        assert_eq!((f.width, f.height), (w, h), "every frame is a full frame");
        frames.push(f.buffer.to_vec());
        delays.push(f.delay);
    }
    (w, h, frames, delays)
}

fn assert_one_line_error(out: &std::process::Output, expect: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    assert!(err.contains(expect), "`{err}` lacks `{expect}`");
}

/// `animate` resamples the trajectory at the GIF's rate: at 10 fps and speed 1
/// a frame every 0.1 simulated s up to the last output row (t = 0.99: the
/// output grid stops before the horizon t = 1), each 10/100 s, of the size asked.
#[test]
fn animate_writes_a_gif_of_the_asked_frames_and_refuses_overwrite() {
    let d = tmpdir("animate");
    let (csv, gif) = (d.join("fj3.csv"), d.join("fj3.gif"));
    let scen = scenario("flexjoint3-linearizing.toml");
    let out = nrfl().arg("simulate").arg(&scen).args(["--set", "sim.t_end=1", "--out", csv.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let animate = |extra: &[&str]| {
        let fps = if extra.contains(&"--fps") { &[][..] } else { &["--fps", "10"][..] };
        nrfl()
            .arg("animate")
            .arg(&csv)
            .arg("--scenario")
            .arg(&scen)
            .args(["--out", gif.to_str().unwrap(), "--size", "320x240"])
            .args(fps)
            .args(extra)
            .output()
            .unwrap()
    };
    let out = animate(&[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (w, h, frames, delays) = decode_gif(&gif);
    assert_eq!((w, h), (320, 240));
    let text = std::fs::read_to_string(&csv).unwrap();
    let t_last: f64 = text.lines().last().unwrap().split(',').next().unwrap().parse().unwrap();
    let expected = (t_last / 0.1 + 1e-9).floor() as usize + 1;
    assert!(expected >= 10, "t_last = {t_last}");
    assert_eq!(frames.len(), expected);
    assert!(delays.iter().all(|&x| x == 10), "{delays:?}");
    // the arm moves: the first and last frames differ
    assert_ne!(frames[0], frames[expected - 1]);
    // an existing GIF is kept without --force, replaced with it
    let before = std::fs::read(&gif).unwrap();
    assert_one_line_error(&animate(&["--fps", "5"]), "--force");
    assert_eq!(std::fs::read(&gif).unwrap(), before);
    let out = animate(&["--fps", "5", "--force"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // 5 fps: a frame every 0.2 s
    assert_eq!(decode_gif(&gif).2.len(), (t_last / 0.2 + 1e-9).floor() as usize + 1);
    // the frame cap speeds the animation up rather than cutting its end
    let out = animate(&["--force", "--max-frames", "4"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(decode_gif(&gif).2.len(), 4);
    assert!(String::from_utf8_lossy(&out.stdout).contains("4 frames"));
}

/// `simulate --animate` draws the PPR robot; with no scenario, `animate` guesses it from the columns.
#[test]
fn simulate_animates_the_ppr_robot() {
    let d = tmpdir("animate-ppr");
    let (csv, gif, gif2) = (d.join("p.csv"), d.join("p.gif"), d.join("q.gif"));
    let out = nrfl()
        .arg("simulate")
        .arg(scenario("ppr-switching.toml"))
        .args(["--set", "sim.t_end=2", "--out", csv.to_str().unwrap(), "--animate", gif.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (w, h, frames, _) = decode_gif(&gif);
    // defaults: 480x360, 15 fps asked = 7/100 s per frame, 2 s at speed 1: t = 0, 0.07, ..., 1.96
    assert_eq!((w, h, frames.len()), (480, 360, 29));
    let out = nrfl().arg("animate").arg(&csv).args(["--out", gif2.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(decode_gif(&gif2).2.len(), 29);
}

#[test]
fn animate_refuses_chained_plants_and_bad_input() {
    let d = tmpdir("animate-bad");
    let (csv, gif) = (d.join("c.csv"), d.join("c.gif"));
    let ch = scenario("chained-in-d.toml");
    // simulate --animate refuses the chained plant before it runs, writing nothing
    let out = nrfl()
        .arg("simulate")
        .arg(&ch)
        .args(["--set", "sim.t_end=1", "--out", csv.to_str().unwrap(), "--animate", gif.to_str().unwrap()])
        .output()
        .unwrap();
    assert_one_line_error(&out, "no mechanism drawing");
    assert!(!csv.exists() && !gif.exists());
    let out = nrfl().arg("simulate").arg(&ch).args(["--set", "sim.t_end=1", "--out", csv.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let animate = |args: &[&str]| nrfl().arg("animate").args(args).args(["--out", gif.to_str().unwrap()]).output().unwrap();
    let (c, s) = (csv.to_str().unwrap(), ch.to_str().unwrap());
    assert_one_line_error(&animate(&[c, "--scenario", s]), "no mechanism drawing");
    assert_one_line_error(&animate(&[c]), "no mechanism drawing");
    let fj = scenario("flexjoint3-linearizing.toml");
    let f = fj.to_str().unwrap();
    assert_one_line_error(&animate(&[c, "--scenario", f]), "no column `q1_1`");
    let missing = d.join("missing.csv");
    assert_one_line_error(&animate(&[missing.to_str().unwrap()]), "cannot read trajectory");
    let bad = d.join("bad.csv");
    std::fs::write(&bad, "t,q1_1,q2_1\n0,1,x\n").unwrap();
    assert_one_line_error(&animate(&[bad.to_str().unwrap()]), "not a number");
    std::fs::write(&bad, "t,q1_1,q2_1\n1,0,0\n0,0,0\n").unwrap();
    assert_one_line_error(&animate(&[bad.to_str().unwrap()]), "back in time");
    let ppr = d.join("p.csv");
    let out = nrfl()
        .arg("simulate")
        .arg(scenario("ppr-in-d.toml"))
        .args(["--set", "sim.t_end=1", "--out", ppr.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success());
    let p = ppr.to_str().unwrap();
    assert_one_line_error(&animate(&[p, "--fps", "0"]), "--fps");
    assert_one_line_error(&animate(&[p, "--fps", "60"]), "--fps");
    assert_one_line_error(&animate(&[p, "--speed=-1"]), "--speed");
    assert_one_line_error(&animate(&[p, "--size", "10x10"]), "--size");
    assert_one_line_error(&animate(&[p, "--to", "5"]), "time window");
    let onto_input = nrfl().args(["animate", p, "--out", p, "--force"]).output().unwrap();
    assert_one_line_error(&onto_input, "is the input");
    assert!(!gif.exists(), "no GIF from bad input");
}
