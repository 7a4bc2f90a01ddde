"""Shards of one sweep mapped over a Dask cluster, merged by nrfl.merge into exactly the single-run file."""

import importlib.util
from pathlib import Path

import pytest

import nrfl
from conftest import ROOT, SCENARIOS

distributed = pytest.importorskip("dask.distributed")


def load_example(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "python" / "examples" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_dask_shards_merge_into_the_single_run(tmp_path):
    ex = load_example("dask_sweep")
    scenario = str(SCENARIOS / "chained-slice.toml")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        merged = ex.dask_sweep(scenario, 5, 441, tmp_path, client)
    single = nrfl.sweep(scenario, n=441, out=tmp_path / "single.csv", progress=False)
    assert (tmp_path / "merged.csv").read_bytes() == (tmp_path / "single.csv").read_bytes()
    assert merged.n == single.n == 441
    assert merged.summary["outcomes"] == single.summary["outcomes"]
    assert [p.name for p in sorted(tmp_path.glob("shard-*.csv"))] == [f"shard-{k}.csv" for k in range(1, 6)]


def test_basin_map_example_writes_a_png(tmp_path):
    pytest.importorskip("matplotlib")
    ex = load_example("basin_map")
    out = tmp_path / "basin.png"
    r = ex.basin_map(str(SCENARIOS / "chained-slice.toml"), 441, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert r.n == 441
