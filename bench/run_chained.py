#!/usr/bin/env python3
"""Scalar C reference of nrfl's sweep benchmark, scenarios/bench-chained.toml.

The closed loop of the chained system (16) under the linearizing feedback (25) of Ge,
Sun, Lee and Spong, "Feedback linearization and stabilization of second-order
non-holonomic chained systems" (all poles at -1), integrated on t in [0, 20] with DOPRI5
(rtol 1e-8, atol 1e-10, nrfl's step control) by c-reference/chained.c, one trajectory
after another on one core.

  python3 bench/run_chained.py --from-csv s.csv
      integrates the starts (x1..x6) of an nrfl samples CSV of bench-chained.toml
  python3 bench/run_chained.py --nrfl target/release/nrfl [--n 20000]
      runs `nrfl sweep scenarios/bench-chained.toml --threads 1` itself (--repeats
      times), then the C reference on the same starts: the speed ratio in one command

Prints one JSON line: C traj/s (best and median of --repeats timed passes over all
starts), rhs per trajectory, ns per right-hand side, nrfl traj/s and the ratio when run,
and the row-by-row agreement with nrfl's CSV: rhs_evals equal, and the largest relative
difference of final_norm = ||x(20)||_2 and max_abs_input. The C code performs nrfl's
floating-point operations in nrfl's order, so these are expected to be 0 (identical).
With --nrfl it also runs `nrfl simulate` from the first start and evaluates the C closed
loop at every state nrfl recorded (trajectory_check_row0: the inputs' largest difference).
Needs gcc (or $CC) and Python 3; the machine should be otherwise idle, or compare only
numbers measured in the same command.
"""
import argparse
import json
import os
import statistics
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import benchlib as bl  # noqa: E402

SCENARIO = os.path.join(bl.REPO, "scenarios", "bench-chained.toml")
AXES = ["x1", "x2", "x3", "x4", "x5", "x6"]
T_END, RTOL, ATOL = 20.0, 1e-8, 1e-10
# nrfl's defaults for this scenario: sim.max_steps = 100000, sim.domain_limit = 1e6
MAX_STEPS, DOMAIN_LIMIT = 100_000, 1e6


def gains(lam, n=6):
    """k_i = C(n, i-1) lam^(n-i+1), (24) with all poles at -lam (as nrfl's gains_all_at)."""
    k, binom = [], 1.0
    for j in range(n):
        k.append(binom * lam ** (n - j))
        binom = binom * (n - j) / (j + 1)
    return k


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--from-csv", metavar="CSV", help="an nrfl samples CSV of scenarios/bench-chained.toml")
    src.add_argument("--nrfl", metavar="BIN", help="an nrfl binary: run its sweep first, then the C reference")
    ap.add_argument("--n", type=int, default=20000, help="samples of the nrfl sweep with --nrfl (default 20000)")
    ap.add_argument("--repeats", type=int, default=3, help="timed passes of C, and nrfl runs (default 3)")
    ap.add_argument("--cflags", default="-O2", help='C compiler flags (default "-O2")')
    ap.add_argument("--libm-cbrt", action="store_true",
                    help="use the C library's cbrt instead of nrfl's (fdlibm) cube root")
    a = ap.parse_args()
    if not 1 <= a.repeats <= 64 or a.n < 1:
        bl.die("need --n >= 1 and 1 <= --repeats <= 64")

    with tempfile.TemporaryDirectory() as tmp:
        nrfl_runs = None
        if a.nrfl:
            rates, cpu, csv_path = bl.run_nrfl(a.nrfl, SCENARIO, [f"sweep.n={a.n}"], tmp, a.repeats, "nrfl")
        else:
            csv_path = a.from_csv
        rows = bl.read_samples(csv_path, AXES)
        if a.nrfl:
            nrfl_runs = (rates, cpu, statistics.fmean(int(r["rhs_evals"]) for r in rows))
        k = gains(1.0)
        starts = [[bl.fnum(r[c]) for c in AXES] + k for r in rows]
        t_end = bl.t_end_of(rows, T_END)

        exe = os.path.join(tmp, "chained")
        bl.compile_c(os.path.join(bl.C_REFERENCE, "chained.c"), exe, a.cflags,
                     ["LIBM_CBRT"] if a.libm_cbrt else [])
        timing, res = bl.c_sweep(exe, starts, tmp, 6, t_end, RTOL, ATOL, MAX_STEPS, DOMAIN_LIMIT, a.repeats)
        report = {"reference": "C DOPRI5, (16) under (25), " + a.cflags + (", libm cbrt" if a.libm_cbrt else ""),
                  "t_end": t_end}
        report.update(bl.speed_report(len(starts), timing, nrfl_runs))
        report["c_rhs_ns"] = bl.c_rhs_ns(exe, starts[:10000], tmp, 200, a.repeats)
        report["agreement"] = bl.compare(rows, res, lambda r: [0.0] * 6)
        if a.nrfl:
            x0 = "[" + ",".join(repr(v) for v in starts[0][:6]) + "]"
            report["trajectory_check_row0"] = bl.trajectory_check(
                a.nrfl, SCENARIO, [f"initial.x={x0}", f"sim.t_end={t_end!r}"], exe, tmp, AXES, ["u1", "u2"], k)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
