#!/usr/bin/env python3
"""C reference of nrfl's robot sweeps: the 2-link flexible-joint robot of Sun, Ge and
Lee, "Stabilization of underactuated mechanical systems: a non-regular backstepping
approach" (section 4, Table 1 with k2 a parameter) under integrator backstepping
(c_i = 4), its closed loop generated into C by sympy (generate.py) and integrated by
the DOPRI5 of ../c-reference/dopri5.h (nrfl's step control), one start after another.

The workload is nrfl's scenarios/flexjoint2-stiffness.toml without the convergence
stop: q(0) = [0, q1_2, 0, pi/8], qdot(0) = 0, (k2, q1_2) sampled in [5, 400] x [-1.5, 1.5],
t in [0, 20], rtol 1e-9, atol 1e-12, domain limit 1e3, at most 50000 steps:

  nrfl sweep scenarios/flexjoint2-stiffness.toml --threads 1 --set sweep.n=200 \\
    --set 'sweep.sampler="uniform"' --set sim.converge_tol=0 --out s.csv --summary s.json --quiet
  python3 bench/flexjoint2/run.py --from-csv s.csv
      integrates the starts (k2, q1_2) of that CSV (its t_final is the horizon)
  python3 bench/flexjoint2/run.py --nrfl target/release/nrfl [--n 200]
      runs that nrfl sweep itself (--repeats times), then the C reference: one command
  python3 bench/flexjoint2/run.py --nrfl target/release/nrfl --states
      the same with k2 fixed at Table 1's 200 and only the start q1_2 varied: one
      model for every sample, which nrfl integrates 8 samples at a time on SIMD lanes
      (a sweep that varies k2 builds a controller per sample and runs them one by one)

--law scaled (default) is nrfl's `backstepping` law (the chain scaled to unit couplings);
--law unscaled backsteps on the chain as it stands, which is nrfl's
`triangular-backstepping` with scaled = false: with --nrfl the sweep then runs that
controller (--set controller.type="triangular-backstepping" --set controller.scaled=false;
from a CSV, pass one made so). Unscaled, the loop rings at ~500 rad/s with torques of
~1e6 N m: most starts leave the domain |x| <= 1e3 within milliseconds, the rest take
~40x the rhs evaluations of the scaled law.

Prints one JSON line: C traj/s (best, median of --repeats passes), rhs per trajectory,
ns per right-hand side (a tight loop, and inside the sweep), the operation count of the
generated code after common-subexpression elimination, nrfl traj/s and the ratio when
run, and the row-by-row agreement with nrfl (peak torque, rhs counts, final distance to
q_e = [0, 0, 0, p7/k2]). The two compute the same closed loop by different formulas
(nrfl: Taylor-mode derivatives; here: symbolic), so they agree to the integration
tolerance, not bit for bit; with --nrfl, `nrfl simulate` from the first start and the C
closed loop evaluated at every state nrfl recorded compare the torques directly
(trajectory_check_row0). Needs gcc (or $CC); the generated headers are committed, and
regenerating them (--regenerate) needs sympy: python3 -m pip install sympy.
"""
import argparse
import json
import os
import random
import re
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
import benchlib as bl  # noqa: E402

SCENARIO = os.path.join(bl.REPO, "scenarios", "flexjoint2-stiffness.toml")
T_END, RTOL, ATOL, DOMAIN_LIMIT, MAX_STEPS = 20.0, 1e-9, 1e-12, 1e3, 50000
K2_TABLE1 = 200.0  # Table 1's k2, fixed by --states
Q21_0, Q22_0 = 0.0, 0.39269908169872414  # the scenario's q(0) but q1_2
P7 = 50.0


def header(law, regenerate):
    path = os.path.join(HERE, f"fj2_rhs_{law}.h")
    if regenerate or not os.path.isfile(path):
        try:
            import sympy  # noqa: F401
        except ImportError:
            bl.die(f"{os.path.relpath(path, bl.REPO)} must be generated, which needs sympy: "
                   "python3 -m pip install sympy")
        subprocess.run([sys.executable, os.path.join(HERE, "generate.py"), "--law", law], check=True)
    with open(path) as f:
        text = f.read()
    m = re.search(r"#define FJ2_OPS_AFTER_CSE (\d+)", text)
    return path, int(m.group(1)) if m else None


def law_sets(law):
    """nrfl's controller for the law: `backstepping` (scaled, the scenario's), or the
    generic construction unscaled."""
    return [] if law == "scaled" else ['controller.type="triangular-backstepping"', "controller.scaled=false"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--from-csv", metavar="CSV", help="an nrfl samples CSV of scenarios/flexjoint2-stiffness.toml")
    src.add_argument("--nrfl", metavar="BIN", help="an nrfl binary: run its sweep first, then the C reference")
    ap.add_argument("--n", type=int, default=200, help="samples of the nrfl sweep with --nrfl (default 200)")
    ap.add_argument("--law", choices=["scaled", "unscaled"], default="scaled")
    ap.add_argument("--states", action="store_true",
                    help="with --nrfl: k2 = 200 for every sample, only q1_2 varied (one model: batched in nrfl)")
    ap.add_argument("--regenerate", action="store_true", help="regenerate the C header with sympy first")
    ap.add_argument("--repeats", type=int, default=3, help="timed passes of C, and nrfl runs (default 3)")
    ap.add_argument("--cflags", default="-O2", help='C compiler flags (default "-O2")')
    a = ap.parse_args()
    if not 1 <= a.repeats <= 64 or a.n < 1:
        bl.die("need --n >= 1 and 1 <= --repeats <= 64")
    hpath, ops = header(a.law, a.regenerate)

    with tempfile.TemporaryDirectory() as tmp:
        nrfl_runs = None
        if a.nrfl:
            sets = [f"sweep.n={a.n}", 'sweep.sampler="uniform"', "sim.converge_tol=0", *law_sets(a.law)]
            if a.states:
                sets += [f"plant.k2={K2_TABLE1!r}", 'sweep.vary=["q1_2"]', "sweep.lower=[-1.5]", "sweep.upper=[1.5]"]
            # one run for the starts; the other repeats alternate with C's passes below
            rates, cpu, csv_path = bl.run_nrfl(a.nrfl, SCENARIO, sets, tmp, 1, "nrfl")
        else:
            csv_path = a.from_csv
        if a.states:
            # the CSV has no k2 column: every sample has the scenario's k2
            rows = [dict(r, k2=repr(K2_TABLE1)) for r in bl.read_samples(csv_path, ["q1_2"])]
        else:
            rows = bl.read_samples(csv_path, ["k2", "q1_2"])
        starts = [[0.0, bl.fnum(r["q1_2"]), Q21_0, Q22_0, 0.0, 0.0, 0.0, 0.0, bl.fnum(r["k2"])] for r in rows]
        t_end = bl.t_end_of(rows, T_END)

        exe = os.path.join(tmp, "fj2")
        bl.compile_c(os.path.join(HERE, "fj2.c"), exe, a.cflags, [f'FJ2_HEADER="{hpath}"'])
        # Interleaved rounds (C, nrfl, C, ...): this VM's speed drifts by up to 2x
        # within a minute, and back-to-back blocks of one program would carry the drift.
        timing, res = bl.c_sweep(exe, starts, tmp, 8, t_end, RTOL, ATOL, MAX_STEPS, DOMAIN_LIMIT, 1)
        for _ in range(a.repeats - 1):
            if a.nrfl:
                more_rates, more_cpu, _ = bl.run_nrfl(a.nrfl, SCENARIO, sets, tmp, 1, "nrfl")
                rates += more_rates
                cpu += more_cpu
            more, _ = bl.c_sweep(exe, starts, tmp, 8, t_end, RTOL, ATOL, MAX_STEPS, DOMAIN_LIMIT, 1)
            timing["wall_s"] += more["wall_s"]
            timing["cpu_s"] += more["cpu_s"]
        if a.nrfl:
            nrfl_runs = (rates, cpu, statistics.fmean(int(r["rhs_evals"]) for r in rows))
        report = {"reference": f"C DOPRI5, flexjoint2 backstepping ({a.law}, sympy cse), {a.cflags}",
                  "t_end": t_end, "ops_after_cse": ops}
        report.update(bl.speed_report(len(starts), timing, nrfl_runs))
        # a tight loop over states spread around the starts (the cost has no data-dependent branches)
        rng = random.Random(9)
        states = [[s[i] + rng.uniform(-0.5, 0.5) for i in range(8)] + [s[8]] for s in starts for _ in range(50)]
        report["c_rhs_ns"] = bl.c_rhs_ns(exe, states[:10000], tmp, 20, a.repeats)
        report["agreement"] = bl.compare(rows, res, lambda r: [0.0, 0.0, 0.0, P7 / bl.fnum(r["k2"]), 0, 0, 0, 0])
        if a.nrfl:
            q0 = f"[0.0,{starts[0][1]!r},{Q21_0!r},{Q22_0!r}]"
            sets = [f"plant.k2={starts[0][8]!r}", f"initial.q={q0}", "sim.converge_tol=0", f"sim.t_end={t_end!r}",
                    *law_sets(a.law)]
            report["trajectory_check_row0"] = bl.trajectory_check(
                a.nrfl, SCENARIO, sets, exe, tmp, ["q1_1", "q1_2", "q2_1", "q2_2", "dq1_1", "dq1_2", "dq2_1", "dq2_2"],
                ["tau_1", "tau_2"], [starts[0][8]])
    print(json.dumps(report))


if __name__ == "__main__":
    main()
