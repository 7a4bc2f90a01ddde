"""Shared helpers of the C benchmark runners (Python 3 standard library only).

The C programs (c-reference/bench_main.h) read and write raw doubles; nrfl's sweeps
write samples CSVs (columns: index, the sampled axes, outcome, t_final, max_abs_input,
switches, final_norm, rhs_evals). These helpers build the C code, feed it the starts
of an nrfl CSV, run nrfl itself when asked, and compare the two row by row.
"""
import csv
import json
import math
import os
import resource
import shutil
import statistics
import struct
import subprocess
import sys

BENCH = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(BENCH)
C_REFERENCE = os.path.join(BENCH, "c-reference")

# d5_result.status of c-reference/dopri5.h, named as nrfl's outcome column
STATUS = {0: "horizon", 1: "step_limit", 2: "solver_failure", 3: "non_finite", 4: "left_domain"}


def die(msg):
    print(f"error: {msg}", file=sys.stderr)
    sys.exit(1)


def compile_c(source, exe, cflags, defines=()):
    """gcc CFLAGS -ffp-contract=off: nrfl (Rust) never fuses a*b+c, and a fused
    multiply-add rounds differently, so results would differ in the last bits."""
    cc = os.environ.get("CC", "gcc")
    if shutil.which(cc) is None:
        die(f"no C compiler `{cc}` on PATH (install gcc, or set CC)")
    cmd = [cc, *cflags.split(), "-ffp-contract=off", *[f"-D{d}" for d in defines],
           "-I", C_REFERENCE, "-o", exe, source, "-lm"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        die(f"compiling {os.path.relpath(source, REPO)} failed:\n{r.stderr}")
    return cmd


def write_rows(path, rows):
    with open(path, "wb") as f:
        for row in rows:
            f.write(struct.pack(f"{len(row)}d", *row))


def run_json(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        die(f"{' '.join(cmd)} failed:\n{r.stderr}")
    return json.loads(r.stdout)


def c_sweep(exe, rows, tmp, dim, t_end, rtol, atol, max_steps, domain_limit, repeats):
    """Integrates every row; returns (timings JSON, per-row results)."""
    inp, out = os.path.join(tmp, "in.bin"), os.path.join(tmp, "out.bin")
    write_rows(inp, rows)
    timing = run_json([exe, "sweep", inp, str(len(rows)), repr(t_end), repr(rtol), repr(atol),
                       str(max_steps), repr(domain_limit), str(repeats), out])
    w = dim + 4
    with open(out, "rb") as f:
        raw = f.read()
    vals = struct.unpack(f"{w * len(rows)}d", raw)
    res = []
    for j in range(len(rows)):
        r = vals[w * j:w * (j + 1)]
        res.append({"x": r[:dim], "max_abs_input": r[dim], "rhs_evals": int(r[dim + 1]),
                    "outcome": STATUS.get(int(r[dim + 2]), "?"), "t_final": r[dim + 3]})
    return timing, res


def c_rhs_ns(exe, rows, tmp, passes, repeats):
    inp = os.path.join(tmp, "rhs.bin")
    write_rows(inp, rows)
    r = run_json([exe, "rhs", inp, str(len(rows)), str(passes), str(repeats)])
    return {"wall": min(r["ns_per_rhs"]), "cpu": min(r["cpu_ns_per_rhs"])}


def read_samples(path, axes):
    """The rows of an nrfl samples CSV, with the given axis columns as floats."""
    if not os.path.isfile(path):
        die(f"no such file: {path}")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in [*axes, "outcome", "final_norm", "rhs_evals", "max_abs_input"]
                   if c not in (reader.fieldnames or [])]
        if missing:
            die(f"{path} is not a samples CSV of the expected scenario: no column(s) {', '.join(missing)}")
        rows = list(reader)
    if not rows:
        die(f"{path} has no rows")
    return rows


def fnum(s):
    return float(s) if s != "" else math.nan


def rel_diff(a, b):
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(a), abs(b))


def norm(x, target):
    """nrfl's final_norm: ||x - x_e||_2, summed left to right."""
    return math.sqrt(sum((v - t) * (v - t) for v, t in zip(x, target)))


def compare(csv_rows, c_res, target_of):
    """Row-by-row agreement of nrfl's CSV with the C results, over the rows that both
    ended at the horizon. The CSV holds ||x(t_final) - x_e||_2, not the state: where x_e
    is not 0 (the robot), ||x_C - x_nrfl|| <= final_norm_C + final_norm_nrfl bounds the
    difference of the final states, reported relative to ||x_e||."""
    both = [(r, c) for r, c in zip(csv_rows, c_res) if r["outcome"] == "horizon" and c["outcome"] == "horizon"]
    out = {"rows": len(csv_rows), "compared": len(both),
           "outcome_mismatches": sum(1 for r, c in zip(csv_rows, c_res) if r["outcome"] != c["outcome"])}
    if not both:
        return out
    fn_c = [norm(c["x"], target_of(r)) for r, c in both]
    fn_n = [fnum(r["final_norm"]) for r, _ in both]
    rhs_n = [int(r["rhs_evals"]) for r, _ in both]
    rhs_c = [c["rhs_evals"] for _, c in both]
    out.update({
        "rhs_evals_equal_rows": sum(1 for a, b in zip(rhs_n, rhs_c) if a == b),
        "rhs_evals_mean_nrfl": statistics.fmean(rhs_n),
        "rhs_evals_mean_c": statistics.fmean(rhs_c),
        "max_abs_input_max_rel_diff": max(rel_diff(c["max_abs_input"], fnum(r["max_abs_input"])) for r, c in both),
        "final_norm_identical_rows": sum(1 for a, b in zip(fn_c, fn_n) if a == b),
        "final_norm_max_rel_diff": max(rel_diff(a, b) for a, b in zip(fn_c, fn_n)),
        "final_norm_max_nrfl": max(fn_n),
        "final_norm_max_c": max(fn_c),
    })
    xe = [math.sqrt(sum(v * v for v in target_of(r))) for r, _ in both]
    if min(xe) > 0:
        out["final_state_max_rel_diff_bound"] = max((a + b) / e for a, b, e in zip(fn_c, fn_n, xe))
    return out


def run_nrfl(nrfl, scenario, sets, tmp, repeats, tag):
    """Runs `nrfl sweep` on one thread REPEATS times. Returns the wall-clock traj/s of
    each run (nrfl's summary), the CPU seconds of each process, and the CSV path."""
    if not (os.path.isfile(nrfl) and os.access(nrfl, os.X_OK)):
        die(f"--nrfl {nrfl}: not an executable (build it: cargo build --release -p nrfl-cli)")
    out, summ = os.path.join(tmp, f"{tag}.csv"), os.path.join(tmp, f"{tag}.json")
    rates, cpu = [], []
    for _ in range(repeats):
        cmd = [nrfl, "sweep", scenario, "--threads", "1", "--quiet", "--force", "--out", out, "--summary", summ]
        for s in sets:
            cmd += ["--set", s]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        r = subprocess.run(cmd, capture_output=True, text=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if r.returncode != 0:
            die(f"{' '.join(cmd)} failed:\n{r.stderr}")
        cpu.append((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))
        with open(summ) as f:
            rates.append(json.load(f)["traj_per_s"])
    return rates, cpu, out


def spread(v):
    return {"best": max(v), "median": statistics.median(v), "all": [round(x, 1) for x in v]}


def t_end_of(rows, default):
    """The horizon the nrfl rows were integrated to (their t_final, when all ended there)."""
    t = {fnum(r["t_final"]) for r in rows if r["outcome"] == "horizon"}
    return t.pop() if len(t) == 1 else default


def speed_report(n, timing, nrfl_runs=None):
    """Speeds of the C sweep (and of nrfl's, when it ran): best and median over the
    repeats, per wall-clock and per CPU second, and CPU ns per rhs inside the sweep."""
    rep = {
        "n": n,
        "c_traj_per_s": spread([n / w for w in timing["wall_s"]]),
        "c_traj_per_cpu_s": spread([n / c for c in timing["cpu_s"]]),
        "rhs_per_traj_c": timing["rhs_total"] / n,
        "c_sweep_ns_per_rhs": min(timing["cpu_s"]) / timing["rhs_total"] * 1e9,
    }
    if nrfl_runs is not None:
        rates, cpu, rhs_per_traj = nrfl_runs
        rep["nrfl_traj_per_s"] = spread(rates)
        rep["nrfl_traj_per_cpu_s"] = spread([n / c for c in cpu])
        rep["nrfl_sweep_ns_per_rhs"] = min(cpu) / (n * rhs_per_traj) * 1e9
        rep["nrfl_over_c"] = rep["nrfl_traj_per_s"]["best"] / rep["c_traj_per_s"]["best"]
        rep["nrfl_over_c_cpu"] = rep["nrfl_traj_per_cpu_s"]["best"] / rep["c_traj_per_cpu_s"]["best"]
        rep["nrfl_over_c_median"] = rep["nrfl_traj_per_s"]["median"] / rep["c_traj_per_s"]["median"]
        rep["nrfl_over_c_cpu_median"] = rep["nrfl_traj_per_cpu_s"]["median"] / rep["c_traj_per_cpu_s"]["median"]
    return rep


def c_eval(exe, rows, tmp, dim, nu):
    """The C right-hand side and inputs at each row's state."""
    inp, out = os.path.join(tmp, "eval_in.bin"), os.path.join(tmp, "eval_out.bin")
    write_rows(inp, rows)
    run_json([exe, "eval", inp, str(len(rows)), out])
    with open(out, "rb") as f:
        raw = f.read()
    w = dim + nu
    vals = struct.unpack(f"{w * len(rows)}d", raw)
    return [vals[w * j:w * (j + 1)] for j in range(len(rows))]


def trajectory_check(nrfl, scenario, sets, exe, tmp, states, inputs, params):
    """Second check, state by state: `nrfl simulate` one start (output at every accepted
    step) and evaluate the C closed loop at nrfl's recorded states. Returns the largest
    relative difference of the inputs over the trajectory, relative to the largest |u|."""
    out = os.path.join(tmp, "traj.csv")
    cmd = [nrfl, "simulate", scenario, "--force", "--out", out]
    for s in sets:
        cmd += ["--set", s]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        die(f"{' '.join(cmd)} failed:\n{r.stderr}")
    with open(out, newline="") as f:
        traj = list(csv.DictReader(f))
    rows = [[float(t[c]) for c in states] + params for t in traj]
    got = c_eval(exe, rows, tmp, len(states), len(inputs))
    want = [[float(t[c]) for c in inputs] for t in traj]
    scale = max(abs(v) for w in want for v in w)
    worst = max(abs(g[len(states) + i] - w[i]) for g, w in zip(got, want) for i in range(len(inputs)))
    return {"states": len(traj), "inputs_max_diff_over_peak": worst / scale, "peak_abs_input": scale}
