//! The example's binary is the whole nrfl CLI with one more plant type.

use std::process::Command;

#[test]
fn the_external_plant_runs_under_the_seed_001_controllers() {
    let scen = concat!(env!("CARGO_MANIFEST_DIR"), "/scaled-chained.toml");
    for controller in ["chained-switching", "chained-linearizing"] {
        let out = Command::new(env!("CARGO_BIN_EXE_nrfl-example-custom-plant"))
            .args(["simulate", scen, "--set", &format!("controller.type={controller}")])
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{controller}: {}", String::from_utf8_lossy(&out.stderr));
        if controller == "chained-switching" {
            // any start converges under the switching controller
            assert!(stdout.contains("converged"), "{stdout}");
        } else {
            // (25) alone is an outcome too (this start is outside W): a row of data, not an error
            assert!(stdout.contains(" at t = "), "{stdout}");
        }
    }
    // its own parameter checks reach the user as one-line errors
    let out =
        Command::new(env!("CARGO_BIN_EXE_nrfl-example-custom-plant")).args(["simulate", scen, "--set", "plant.a=0"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("plant.a"));
}

/// A sweep of the outside plant under (25), over its parameter `a` and a start
/// coordinate: with the dynamics and the normal form's maps on symbols it runs
/// on lanes (law and plant one tape per sample), and its rows are the bytes of
/// the one-at-a-time run; the starts reach more than one outcome.
#[test]
fn the_external_plant_sweeps_on_lanes_with_the_rows_of_single_runs() {
    let bin = env!("CARGO_BIN_EXE_nrfl-example-custom-plant");
    let scen = concat!(env!("CARGO_MANIFEST_DIR"), "/scaled-chained.toml");
    let dir = std::env::temp_dir().join(format!("nrfl-custom-sweep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut rows = Vec::new();
    for mode in [None, Some("--no-batch")] {
        let out = dir.join(format!("rows{}.csv", rows.len()));
        let mut args: Vec<String> = ["sweep", scen, "--quiet", "--force", "--threads", "2"].map(String::from).to_vec();
        args.extend(["--out".into(), out.display().to_string()]);
        for set in [
            "controller.type=\"chained-linearizing\"",
            // near the chained-form paper's start in D, in this plant's coordinates (y3 = a x5)
            "initial.x=[21.0, -6.0, 0.01, 0.0, 2.5, 0.025]",
            "sim.t_end=40",
            "sweep.n=64",
            "sweep.vary=[\"a\", \"y1\"]",
            "sweep.lower=[1.5, 15.0]",
            "sweep.upper=[3.5, 25.0]",
        ] {
            args.extend(["--set".into(), set.into()]);
        }
        args.extend(mode.map(String::from));
        let run = std::process::Command::new(bin).args(&args).output().unwrap();
        assert!(run.status.success(), "{mode:?}: {}", String::from_utf8_lossy(&run.stderr));
        rows.push(std::fs::read_to_string(&out).unwrap());
    }
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(rows[0], rows[1], "batched rows differ from one-at-a-time rows");
    let col = rows[0].lines().next().and_then(|h| h.split(',').position(|c| c == "outcome")).expect("an outcome column");
    let outcomes: std::collections::BTreeSet<&str> = rows[0].lines().skip(1).filter_map(|l| l.split(',').nth(col)).collect();
    assert!(outcomes.len() >= 2, "{outcomes:?}");
}

/// The outside flexible-joint robot (src/flex3.rs, from the `FlexJointModel`
/// building block) runs under both generic cascade controllers from scenario
/// files, and `nrfl check` lists and passes the cascade assumptions for it.
#[test]
fn the_external_flexible_joint_robot_runs_under_the_generic_controllers() {
    let bin = env!("CARGO_BIN_EXE_nrfl-example-custom-plant");
    for file in ["flex3-cascade-linearizing.toml", "flex3-triangular.toml"] {
        let scen = format!("{}/{file}", env!("CARGO_MANIFEST_DIR"));
        let out = Command::new(bin).args(["simulate", &scen]).output().unwrap();
        assert!(out.status.success(), "{file}: {}", String::from_utf8_lossy(&out.stderr));
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(stdout.contains(": converged at t = "), "{file}: {stdout}");
        let out = Command::new(bin).args(["check", &scen]).output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(out.status.code(), Some(0), "{file}: {stdout}");
        for line in [
            "the linearization paper's Assumptions 1-3",
            "the linearization paper's Assumption 4",
            "the linearization paper's Theorem 1",
            "the backstepping paper's Assumption 1",
            "controller can be built",
        ] {
            assert!(stdout.lines().any(|l| l.starts_with("holds") && l.contains(line)), "{file}: no passing `{line}` line in {stdout}");
        }
    }
    // m_12 = 0 breaks Assumption 4 / the rank of Mg: check names the entry and exits 1
    let scen = format!("{}/flex3-triangular.toml", env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(bin).args(["check", &scen, "--set", "plant.coupling=[0.0, 0.1]"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(stdout.lines().any(|l| l.starts_with("FAILS") && l.contains("(Mg)[1][2]")), "{stdout}");
}
