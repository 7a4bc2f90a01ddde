//! The example runs end to end (CI builds and runs it).

#[test]
fn the_basin_example_runs_and_its_shards_merge_exactly() {
    let dir = std::env::temp_dir().join(format!("nrfl-basin-example-{}", std::process::id()));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_nrfl-example-basin-in-code")).arg(&dir).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("identical to the single run: true"), "{stdout}");
    // with the motors at the static balance every sampled link start converges (exact model)
    assert!(stdout.contains("25 of 25 converge"), "{stdout}");
    // the parameter sweep: batched as a family of models, the same rows as one at a time
    assert!(stdout.contains("rows identical: true"), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}
