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
    let out = Command::new(env!("CARGO_BIN_EXE_nrfl-example-custom-plant")).args(["simulate", scen, "--set", "plant.a=0"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("plant.a"));
}
