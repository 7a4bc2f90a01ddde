"""The Python API against the nrfl CLI: the same numbers, files and messages."""

import csv
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import nrfl

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    tomllib = None

from conftest import ROOT, SCENARIOS

SLICE = SCENARIOS / "chained-slice.toml"
PPR = SCENARIOS / "ppr-switching.toml"
TIMING = {"wall_time_s", "traj_per_s"}


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def untimed(summary):
    return {k: v for k, v in summary.items() if k not in TIMING}


# ------------------------------------------------------------------ registry


def test_types_lists_every_type_the_scenarios_use():
    t = nrfl.types()
    assert t["plants"] == ["chained", "flexjoint", "flexjoint2", "ppr"]
    assert t["controllers"] == ["backstepping", "cascade-linearizing", "chained-high-order", "chained-linearizing",
                                "chained-switching", "flexjoint-linearizing", "triangular-backstepping"]
    files = sorted(SCENARIOS.glob("*.toml"))
    assert len(files) >= 10
    for f in files:
        doc = tomllib.loads(f.read_text())
        assert doc["plant"]["type"] in t["plants"], f
        assert doc["controller"]["type"] in t["controllers"], f


# ------------------------------------------------------------------ simulate


def test_simulate_prints_converged_for_the_readme_line():
    r = nrfl.simulate(str(PPR))
    assert r.outcome == "converged"
    assert r.state_names == ["q1", "q2", "q3", "dq1", "dq2", "dq3"]
    assert r.input_names == ["Fx", "Fy"]
    assert r.states.shape == (len(r.t), 6) and r.inputs.shape == (len(r.t), 2)
    assert r.transformed.shape[1] == len(r.transformed_names) > 0
    assert r.modes is not None and len(r.modes) == len(r.t)
    assert r.summary["outcome"] == "converged"


def test_simulate_equals_the_cli_trajectory_and_summary(cli, tmp_path):
    cli("simulate", PPR, "--out", tmp_path / "t.csv", "--summary", tmp_path / "s.json", "--set", "controller.lambda=1.5")
    r = nrfl.simulate(PPR, controller__lambda=1.5)
    header, rows = read_csv(tmp_path / "t.csv")
    assert header == ["t", *r.state_names, *r.input_names, *r.transformed_names, "mode"]
    numbers = np.array([[float(v) for v in row[:-1]] for row in rows])
    got = np.column_stack([r.t, r.states, r.inputs, r.transformed])
    assert got.shape == numbers.shape
    assert np.array_equal(got, numbers), "not bit for bit"
    assert [row[-1] for row in rows] == r.modes
    assert r.summary == json.loads((tmp_path / "s.json").read_text())
    assert np.array_equal(r["q1"], r.states[:, 0])
    df = r.to_pandas()
    assert list(df.columns) == header


def test_overrides_by_dict_keyword_and_cli_strings_agree():
    a = nrfl.simulate(PPR, set={"controller.lambda": 1.5, "sim.t_end": 5})
    b = nrfl.simulate(PPR, controller__lambda=1.5, sim__t_end=5)
    c = nrfl.simulate(PPR, set=["controller.lambda=1.5", "sim.t_end=5"])
    assert a.summary == b.summary == c.summary
    assert np.array_equal(a.states, b.states)
    assert a.t[-1] <= 5.0


def test_scenario_as_dict_and_as_toml_text():
    text = PPR.read_text()
    doc = tomllib.loads(text)
    a = nrfl.simulate(PPR, sim__t_end=3)
    b = nrfl.simulate(text, sim__t_end=3)
    c = nrfl.simulate(doc, sim__t_end=3)
    assert np.array_equal(a.states, b.states) and np.array_equal(a.states, c.states)
    assert a.outcome == b.outcome == c.outcome


# ------------------------------------------------------------------ errors


ERROR_CASES = [
    ("missing.toml", []),
    ("ppr-in-d.toml", ["plant.type=foo"]),
    ("ppr-in-d.toml", ["controller.type=bar"]),
    ("ppr-in-d.toml", ["initial.q=[1,2]"]),
    ("ppr-in-d.toml", ["plant.m1=-1"]),
    ("ppr-in-d.toml", ["plant.foo=1"]),
    ("ppr-in-d.toml", ["controller.lambda=-1"]),
    ("ppr-in-d.toml", ["initial.q=[1,2,1.5707963267948966]"]),
    ("ppr-in-d.toml", ["sim.method=rk45"]),
    ("ppr-in-d.toml", ["nokey"]),
    ("chained-in-d.toml", ["initial.x=[1,0,0,0,0,0]"]),
]


@pytest.mark.parametrize("name,sets", ERROR_CASES)
def test_bad_input_raises_valueerror_with_the_cli_message(cli, name, sets):
    path = SCENARIOS / name
    args = ["simulate", path]
    for s in sets:
        args += ["--set", s]
    p = cli(*args, check=False)
    assert p.returncode == 2
    expected = p.stderr.strip().removeprefix("error: ")
    with pytest.raises(ValueError) as e:
        nrfl.simulate(path, set=sets)
    assert isinstance(e.value, nrfl.ScenarioError)
    assert str(e.value) == expected


def test_bad_sweep_input_raises_with_the_cli_message(cli, tmp_path):
    p = cli("sweep", SLICE, "--set", "sweep.vary=[\"x9\",\"x2\"]", "--out", tmp_path / "a.csv", check=False)
    assert p.returncode == 2
    with pytest.raises(nrfl.ScenarioError) as e:
        nrfl.sweep(SLICE, vary=["x9", "x2"], out=tmp_path / "b.csv")
    assert str(e.value) == p.stderr.strip().removeprefix("error: ")
    with pytest.raises(ValueError, match="shard"):
        nrfl.sweep(SLICE, n=441, shard=(3, 2))
    with pytest.raises(ValueError, match="threads"):
        nrfl.sweep(SLICE, n=441, threads=0)


# ------------------------------------------------------------------ check


def test_check_returns_what_the_cli_writes(cli, tmp_path):
    for name in ["ppr-in-d.toml", "flexjoint2-backstepping.toml"]:
        cli("check", SCENARIOS / name, "--json", tmp_path / "c.json", check=False)
        got = nrfl.check(SCENARIOS / name)
        assert got == json.loads((tmp_path / "c.json").read_text())
        assert got and set(got[0]) == {"assumption", "source", "holds", "detail"}


# ------------------------------------------------------------------ sweeps


@pytest.fixture(scope="module")
def slice_cli(cli, tmp_path_factory):
    """The CLI's sweep of a 21 x 21 grid of chained-slice.toml."""
    d = tmp_path_factory.mktemp("cli")
    cli("sweep", SLICE, "--set", "sweep.n=441", "--out", d / "cli.csv", "--summary", d / "cli.json", "--quiet")
    return d


def test_sweep_out_is_the_cli_file_byte_for_byte(slice_cli, tmp_path):
    out = tmp_path / "py.csv"
    r = nrfl.sweep(SLICE, n=441, out=out, progress=False)
    assert out.read_bytes() == (slice_cli / "cli.csv").read_bytes()
    assert Path(str(out) + ".scenario.toml").read_bytes() == (slice_cli / "cli.csv.scenario.toml").read_bytes()
    assert untimed(r.summary) == untimed(json.loads((slice_cli / "cli.json").read_text()))
    assert r.out == str(out)
    header, rows = read_csv(out)
    assert r.columns == header
    assert np.array_equal(r["x1"], [float(row[1]) for row in rows])
    assert list(r["outcome"]) == [row[3] for row in rows]
    with pytest.raises(ValueError, match="exists"):
        nrfl.sweep(SLICE, n=441, out=out)
    nrfl.sweep(SLICE, n=441, out=out, force=True, threads=1)
    assert out.read_bytes() == (slice_cli / "cli.csv").read_bytes()


def test_sweep_in_memory_has_the_file_columns(slice_cli):
    r = nrfl.sweep(SLICE, n=441, threads=2)
    f = nrfl.read_samples(slice_cli / "cli.csv")
    assert r.columns == f.columns == ["index", "x1", "x2", "outcome", "t_final", "max_abs_input", "switches",
                                      "final_norm", "rhs_evals", "in_d", "in_w"]
    for c in r.columns:
        np.testing.assert_array_equal(r[c], f[c], err_msg=c)
    assert r["outcome"].dtype.kind == "U"
    assert r["in_w"].dtype == bool
    assert untimed(r.summary) == untimed(json.loads((slice_cli / "cli.json").read_text()))
    assert r.summary["n"] == 441 and 0 < r.basin_fraction < 1
    df = r.to_pandas()
    assert list(df.columns) == r.columns and len(df) == 441
    assert set(df["outcome"]) <= {"converged", "singular", "horizon", "step_limit", "left_domain"}


def test_shards_merge_into_the_single_run_file(slice_cli, tmp_path):
    shards = []
    for k in (1, 2, 3):
        p = tmp_path / f"shard-{k}.csv"
        r = nrfl.sweep(SLICE, n=441, shard=(k, 3), out=p, progress=False)
        assert r.n == 147
        shards.append(p)
    m = nrfl.merge(shards, tmp_path / "all.csv")
    assert (tmp_path / "all.csv").read_bytes() == (slice_cli / "cli.csv").read_bytes()
    assert m.n == 441
    with pytest.raises(ValueError, match="missing"):
        nrfl.merge(shards[::2], tmp_path / "gap.csv")


def test_replay_equals_the_cli_replay(cli, slice_cli, tmp_path):
    cli("replay", slice_cli / "cli.csv", 200, "--out", tmp_path / "r.csv", "--summary", tmp_path / "r.json")
    r = nrfl.replay(slice_cli / "cli.csv", 200)
    _, rows = read_csv(tmp_path / "r.csv")
    assert np.array_equal(np.column_stack([r.t, r.states, r.inputs, r.transformed]), np.array(rows, dtype=float))
    assert r.summary == json.loads((tmp_path / "r.json").read_text())
    assert r.outcome == nrfl.read_samples(slice_cli / "cli.csv")["outcome"][200]


def test_progress_callback_reaches_the_total():
    seen = []
    nrfl.sweep(SLICE, n=441, progress=lambda done, total: seen.append((done, total)), set={"sweep.chunk": 64})
    assert seen and seen[-1] == (441, 441)
    assert all(a[0] <= b[0] for a, b in zip(seen, seen[1:]))


def test_sweep_releases_the_gil():
    ticks = 0
    done = threading.Event()

    def work():
        nrfl.sweep(SLICE, n=1681, threads=1, progress=False)
        done.set()

    th = threading.Thread(target=work)
    th.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    th.join()
    assert ticks > 20


def test_ctrl_c_stops_a_sweep_and_resume_completes_it(tmp_path):
    import _thread
    import signal

    # A process started in the background by a non-interactive shell (`cmd &`,
    # nohup) inherits SIGINT ignored, Python then installs no handler and
    # interrupt_main does nothing: the sweep ran to its end. Install Python's.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    out = tmp_path / "big.csv"
    timer = threading.Timer(0.5, _thread.interrupt_main)
    t0 = time.monotonic()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        nrfl.sweep(SLICE, out=out, threads=2, progress=False, set={"sweep.chunk": 256})
    stopped = time.monotonic() - t0
    timer.cancel()
    signal.signal(signal.SIGINT, previous)
    _, rows = read_csv(out)
    assert stopped < 10
    assert 0 < len(rows) < 25921 or stopped < 0.6
    r = nrfl.sweep(SLICE, out=out, resume=True, threads=2, progress=False, set={"sweep.chunk": 256})
    assert r.n == 25921
    assert np.array_equal(r["index"], np.arange(25921))
    assert r.summary["simulated_this_run"] == 25921 - len(rows)


def test_refined_sweep_equals_the_cli_file(cli, tmp_path):
    cli("sweep", SLICE, "--set", "sweep.n=441", "--set", "sweep.refine=2", "--out", tmp_path / "cli.csv", "--quiet")
    r = nrfl.sweep(SLICE, n=441, set={"sweep.refine": 2}, out=tmp_path / "py.csv", progress=False)
    assert (tmp_path / "py.csv").read_bytes() == (tmp_path / "cli.csv").read_bytes()
    m = nrfl.sweep(SLICE, n=441, set={"sweep.refine": 2})
    assert m.summary["refinement"]["simulated"] == m.n == r.n < 441
    np.testing.assert_array_equal(m["index"], r["index"])
    with pytest.raises(ValueError, match="not available with sweep.refine"):
        nrfl.sweep(SLICE, n=441, set={"sweep.refine": 2}, shard=(1, 2))
