"""A sweep spread over a Dask cluster: one shard per task, merged into exactly
the single-run file.

    python python/examples/dask_sweep.py [SCENARIO] [--shards 4] [--n 1681] [--out DIR]

Each task runs ``nrfl.sweep(..., shard=(k, N), out=...)``, writing its own
shard file; ``nrfl.merge`` joins them. Shards are contiguous index ranges and
sample i depends only on (seed, i), so the merged file equals a single run's
byte for byte, which this script checks. The cluster here is a LocalCluster
(2 workers); point ``Client`` at a real scheduler to use more machines (each
worker then writes to a shared filesystem, or returns the file's bytes).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import nrfl

ROOT = Path(__file__).resolve().parents[2]


def run_shard(scenario: str, k: int, n_shards: int, out_dir: str, n: int) -> str:
    """One task: shard k of n_shards to its own file (one thread: the cluster parallelizes)."""
    out = Path(out_dir) / f"shard-{k}.csv"
    nrfl.sweep(scenario, n=n, shard=(k, n_shards), out=out, threads=1, force=True, progress=False)
    return str(out)


def dask_sweep(scenario: str, n_shards: int, n: int, out_dir: Path, client) -> nrfl.SweepResult:
    futures = client.map(run_shard, [scenario] * n_shards, range(1, n_shards + 1), [n_shards] * n_shards,
                         [str(out_dir)] * n_shards, [n] * n_shards, pure=False)
    shards = client.gather(futures)
    return nrfl.merge(shards, out_dir / "merged.csv", force=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "chained-slice.toml"))
    ap.add_argument("--shards", type=int, default=4)
    ap.add_argument("--n", type=int, default=1681, help="samples (a grid needs m^2; default 41 x 41)")
    ap.add_argument("--out", type=Path, default=None, help="folder for the shard and merged files")
    args = ap.parse_args()

    from dask.distributed import Client, LocalCluster

    out_dir = args.out or Path(tempfile.mkdtemp(prefix="nrfl-dask-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, Client(cluster) as client:
        t0 = time.perf_counter()
        merged = dask_sweep(args.scenario, args.shards, args.n, out_dir, client)
        t_dask = time.perf_counter() - t0
    t0 = time.perf_counter()
    single = nrfl.sweep(args.scenario, n=args.n, out=out_dir / "single.csv", threads=2, force=True, progress=False)
    t_single = time.perf_counter() - t0
    same = (out_dir / "merged.csv").read_bytes() == (out_dir / "single.csv").read_bytes()
    s = merged.summary
    print(f"{args.shards} shards on a 2-worker cluster: {merged.n} samples in {t_dask:.2f} s, "
          f"basin {s['basin_fraction']:.4f} [{s['basin_wilson95'][0]:.4f}, {s['basin_wilson95'][1]:.4f}], outcomes {s['outcomes']}")
    print(f"single run: {single.n} samples in {t_single:.2f} s; merged file == single-run file: {same}")
    print(f"files in {out_dir}")
    if not same:
        raise SystemExit("the merged file differs from the single run")


if __name__ == "__main__":
    main()
