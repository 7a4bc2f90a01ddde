"""nrfl: nonregular feedback control of underactuated mechanical systems.

Python bindings of the nrfl Rust engine. Every function runs the same library
code as the ``nrfl`` command line, so numbers, files and error messages are the
CLI's:

- :func:`simulate` - one run of a scenario (``nrfl simulate``)
- :func:`sweep` - a Monte Carlo map of where a controller works (``nrfl sweep``)
- :func:`merge` - shard files of one sweep into the single-run file (``nrfl merge``)
- :func:`replay` - rerun one sample of a sweep (``nrfl replay``)
- :func:`check` - the papers' structural assumptions for a scenario (``nrfl check --json``)
- :func:`types` - the registered plant and controller types

**Scenarios** are given as a path (``str`` or :class:`os.PathLike`), as TOML text
(a ``str`` that contains a newline or ``=``), or as a ``dict`` of tables
(``{"plant": {"type": "ppr"}, "controller": {...}, ...}``).

**Overrides** are the CLI's ``--set KEY=VALUE``: every override is a dotted key
into the scenario. Give them as ``set={"controller.lambda": 2}`` or as keyword
arguments with ``__`` for the dot (``controller__lambda=2``); both may be mixed
and are applied in that order (``set`` first). Values are Python numbers,
strings, booleans or lists of them; ``set`` also takes the CLI's own strings,
``set=["controller.lambda=2"]``.

Bad input raises :class:`ScenarioError` (a :class:`ValueError`) with the CLI's
one-line message. Runs release the GIL; sweeps stop on Ctrl-C
(:class:`KeyboardInterrupt`) after the chunk in flight, leaving a resumable file.
"""

from __future__ import annotations

import json
import math
import os
import sys
from typing import Any, Callable, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _nrfl
from ._nrfl import ScenarioError

__version__: str = _nrfl.__version__

__all__ = [
    "ScenarioError",
    "SimulationResult",
    "SweepResult",
    "check",
    "merge",
    "read_samples",
    "replay",
    "simulate",
    "sweep",
    "types",
]

Scenario = Union[str, "os.PathLike[str]", Mapping[str, Any]]
"""A scenario: a path, TOML text, or a dict of tables."""


# --------------------------------------------------------------------------- input


def _source(scenario: Scenario) -> Tuple[str, str]:
    if isinstance(scenario, Mapping):
        return "json", json.dumps(scenario, allow_nan=True)
    if isinstance(scenario, os.PathLike):
        return "path", os.fspath(scenario)
    if isinstance(scenario, str):
        if "\n" in scenario or "=" in scenario:
            return "toml", scenario
        return "path", scenario
    raise TypeError(f"scenario must be a path, TOML text or a dict, not {type(scenario).__name__}")


def _toml_value(v: Any) -> str:
    """A Python value as a TOML literal (the VALUE of ``--set KEY=VALUE``)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"override value {v!r}: use a number, string, bool or a list of them")


Overrides = Union[None, Mapping[str, Any], Sequence[str]]
"""Overrides: a dict ``{"controller.lambda": 2}``, or the CLI's ``["controller.lambda=2"]``."""


def _overrides(set: Overrides, kwargs: Mapping[str, Any]) -> List[str]:
    out: List[str] = []
    if isinstance(set, Mapping):
        for key, value in set.items():
            out.append(f"{key}={_toml_value(value)}")
    elif isinstance(set, str):
        out.append(set)
    elif set is not None:
        out.extend(str(s) for s in set)
    for key, value in kwargs.items():
        out.append(f"{key.replace('__', '.')}={_toml_value(value)}")
    return out


# --------------------------------------------------------------------------- simulate


class SimulationResult:
    """One run: the trajectory at the output points and how it ended.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Output times.
    states : ndarray, shape (N, n_states)
        The plant's state, columns named by ``state_names``.
    inputs : ndarray, shape (N, n_inputs)
        The control inputs, columns named by ``input_names``.
    transformed : ndarray, shape (N, n_transformed)
        The controller's transformed coordinates (e.g. the chained state and
        ``z`` of (18)); zero columns when the controller has none.
    modes : list of str or None
        The mode at each output point, for switching controllers.
    outcome : str
        ``converged``, ``singular``, ``horizon``, ``step_limit``, ``left_domain``, ...
    summary : dict
        The JSON that ``nrfl simulate --summary`` writes.
    """

    def __init__(self, raw: Dict[str, Any]):
        data: np.ndarray = raw["data"]
        header: List[str] = list(raw["header"])
        ns, ni, nt = raw["n_states"], raw["n_inputs"], raw["n_transformed"]
        self.header: List[str] = header
        self.data: np.ndarray = data
        self.t: np.ndarray = data[:, 0]
        self.states: np.ndarray = data[:, 1 : 1 + ns]
        self.state_names: List[str] = header[1 : 1 + ns]
        self.inputs: np.ndarray = data[:, 1 + ns : 1 + ns + ni]
        self.input_names: List[str] = header[1 + ns : 1 + ns + ni]
        self.transformed: np.ndarray = data[:, 1 + ns + ni : 1 + ns + ni + nt]
        self.transformed_names: List[str] = header[1 + ns + ni : 1 + ns + ni + nt]
        self.modes: Optional[List[str]] = raw["modes"]
        self.outcome: str = raw["outcome"]
        self.summary: Dict[str, Any] = json.loads(raw["summary"])

    @property
    def t_final(self) -> float:
        """The time the run ended."""
        return float(self.summary["t_final"])

    def __getitem__(self, name: str) -> np.ndarray:
        """A column of the trajectory CSV by name (``"t"``, ``"q1"``, ``"Fx"``, ``"x5"``, ``"mode"``)."""
        if name == "mode" and self.modes is not None:
            return np.array(self.modes)
        try:
            return self.data[:, self.header.index(name)]
        except ValueError:
            raise KeyError(name) from None

    def to_pandas(self):
        """The trajectory as a :class:`pandas.DataFrame` (the columns of ``nrfl simulate --out``)."""
        import pandas as pd

        df = pd.DataFrame(self.data, columns=self.header[: self.data.shape[1]])
        if self.modes is not None:
            df["mode"] = self.modes
        return df

    def __repr__(self) -> str:
        return (
            f"<SimulationResult {self.summary.get('scenario', '')!r}: {self.outcome} at t = {self.t_final:.4g}, "
            f"{len(self.t)} points, states {self.state_names}>"
        )


def simulate(scenario: Scenario, *, set: Overrides = None, **overrides: Any) -> SimulationResult:
    """Simulate a scenario, as ``nrfl simulate`` does.

    Parameters
    ----------
    scenario : path, TOML text or dict
        The scenario ([plant], [controller], [initial], [sim]; a [sweep] table is ignored).
    set : dict or list of str, optional
        Overrides by dotted key, e.g. ``{"controller.lambda": 1.5, "initial.q": [5, 0, 0.785]}``,
        or as the CLI's ``--set`` strings, ``["controller.lambda=1.5"]``.
    **overrides
        More overrides, ``__`` standing for the dot: ``controller__lambda=1.5``.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ScenarioError
        Bad input, with the CLI's one-line message.

    Examples
    --------
    >>> r = nrfl.simulate("scenarios/ppr-switching.toml", controller__lambda=1.5)
    >>> r.outcome, r.states.shape
    """
    kind, text = _source(scenario)
    return SimulationResult(_nrfl.simulate(kind, text, _overrides(set, overrides)))


def replay(samples_csv: Union[str, "os.PathLike[str]"], index: int) -> SimulationResult:
    """Rerun sample ``index`` of a sweep's samples file, as ``nrfl replay`` does
    (from the resolved scenario kept beside it as ``samples_csv + ".scenario.toml"``)."""
    return SimulationResult(_nrfl.replay(os.fspath(samples_csv), int(index)))


def check(scenario: Scenario, *, set: Overrides = None, **overrides: Any) -> List[Dict[str, Any]]:
    """The structural assumptions of the papers for the scenario's plant, and whether
    the controller accepts it: a list of dicts with ``assumption``, ``source``,
    ``holds`` and ``detail``, as ``nrfl check --json`` writes."""
    kind, text = _source(scenario)
    return json.loads(_nrfl.check(kind, text, _overrides(set, overrides)))


def types() -> Dict[str, List[str]]:
    """The registered ``type`` names: ``{"plants": [...], "controllers": [...]}``."""
    return {k: list(v) for k, v in _nrfl.types().items()}


# --------------------------------------------------------------------------- sweeps


class SweepResult(Mapping[str, np.ndarray]):
    """The rows of a sweep as columns, in index order.

    A read-only mapping from the CSV's column names to arrays: ``index``, the
    varied names (e.g. ``x1``), ``outcome`` (array of str), ``t_final``,
    ``max_abs_input``, ``switches``, ``final_norm``, ``rhs_evals`` and
    ``in_<set>`` (bool) per set the controller certifies.

    Attributes
    ----------
    summary : dict
        The JSON ``nrfl sweep --summary`` writes (outcome counts, basin fraction
        with its 95 % Wilson interval, counterexamples, timing, scenario hash).
    out : str or None
        The samples file, when the sweep was written to one.
    """

    def __init__(self, raw: Dict[str, Any], out: Optional[str] = None):
        cols = dict(raw["columns"])
        cols["outcome"] = np.array(cols["outcome"], dtype=str)
        self._names: List[str] = list(raw["names"])
        self._cols: Dict[str, np.ndarray] = {k: cols[k] for k in self._names}
        self.summary: Dict[str, Any] = json.loads(raw["summary"])
        self.out: Optional[str] = out

    @property
    def columns(self) -> List[str]:
        """The column names, in CSV order."""
        return list(self._names)

    @property
    def axes(self) -> List[str]:
        """The varied names."""
        return self._names[1 : self._names.index("outcome")]

    @property
    def basin_fraction(self) -> float:
        """Converged samples over all samples."""
        return float(self.summary["basin_fraction"])

    def __getitem__(self, name: str) -> np.ndarray:
        return self._cols[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    @property
    def n(self) -> int:
        """The number of rows."""
        return int(len(self._cols["index"]))

    def to_pandas(self):
        """The rows as a :class:`pandas.DataFrame` (the columns of the samples CSV)."""
        import pandas as pd

        return pd.DataFrame({k: self._cols[k] for k in self._names})

    def __repr__(self) -> str:
        s = self.summary
        return f"<SweepResult {self.n} rows, basin {s.get('basin_fraction', 0):.4f}, outcomes {s.get('outcomes')}>"


ProgressArg = Union[None, bool, Callable[[int, int], Any]]


def _progress(progress: ProgressArg) -> Tuple[Optional[Callable[[int, int], Any]], Callable[[], None]]:
    """A (callback, close) pair: tqdm when asked (or, by default, when installed and
    stderr is a terminal), the user's callable, or nothing."""
    if callable(progress):
        return progress, lambda: None
    if progress is False:
        return None, lambda: None
    if progress is None and not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()):
        return None, lambda: None
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None, lambda: None
    bar: Dict[str, Any] = {}

    def update(done: int, total: int) -> None:
        if "bar" not in bar:
            bar["bar"] = tqdm(total=total, unit="samples", smoothing=0.1)
        b = bar["bar"]
        b.update(done - b.n)

    def close() -> None:
        if "bar" in bar:
            bar["bar"].close()

    return update, close


def sweep(
    scenario: Scenario,
    n: Optional[int] = None,
    vary: Optional[Sequence[str]] = None,
    lower: Optional[Sequence[float]] = None,
    upper: Optional[Sequence[float]] = None,
    shard: Optional[Tuple[int, int]] = None,
    threads: Optional[int] = None,
    out: Union[None, str, "os.PathLike[str]"] = None,
    resume: bool = False,
    force: bool = False,
    progress: ProgressArg = None,
    *,
    seed: Optional[int] = None,
    sampler: Optional[str] = None,
    batched: bool = True,
    set: Overrides = None,
    **overrides: Any,
) -> SweepResult:
    """Run a Monte Carlo sweep, as ``nrfl sweep`` does.

    Parameters
    ----------
    scenario : path, TOML text or dict
        A scenario with a ``[sweep]`` table (or one given here through ``n``,
        ``vary``, ``lower``, ``upper``).
    n, vary, lower, upper, seed, sampler : optional
        Shorthands for the overrides ``sweep.n``, ``sweep.vary``, ... (a grid
        needs ``n = m**d``; samplers ``"grid"``, ``"uniform"``, ``"sobol"``, ``"lhs"``).
    shard : (k, n), optional
        Run only shard ``k`` of ``n`` (1-based, contiguous index ranges; join
        the shard files with :func:`merge`).
    threads : int, optional
        Worker threads (default: all cores).
    out : path, optional
        Stream the rows to this samples CSV (the same bytes as ``nrfl sweep
        --out``) with the sidecar ``out + ".scenario.toml"``; without it the
        rows stay in memory.
    resume : bool
        Complete an interrupted ``out`` file.
    force : bool
        Overwrite an existing ``out`` file.
    progress : None, bool or callable
        ``None``: a tqdm bar if tqdm is installed and stderr is a terminal;
        ``True``: a tqdm bar if tqdm is installed; ``False``: none; a callable
        ``f(done, total)`` is called from the calling thread after every chunk.
    batched : bool
        Integrate samples in SIMD lanes (default; the same rows bit for bit).
    set, **overrides
        Overrides by dotted key, as for :func:`simulate`.

    Returns
    -------
    SweepResult
        The rows as columns by name, ``.summary``, ``.to_pandas()``.

    Raises
    ------
    ScenarioError
        Bad input, with the CLI's one-line message.
    KeyboardInterrupt
        On Ctrl-C: the sweep stops after the chunk in flight; an ``out`` file
        keeps its finished chunks and can be completed with ``resume=True``.
    """
    kind, text = _source(scenario)
    shorthands = {"sweep.n": n, "sweep.vary": vary, "sweep.lower": lower, "sweep.upper": upper, "sweep.seed": seed, "sweep.sampler": sampler}
    sets = [f"{k}={_toml_value(v)}" for k, v in shorthands.items() if v is not None]
    sets += _overrides(set, {})
    if shard is not None:
        if len(shard) != 2:
            raise ScenarioError(f"shard {shard!r}: expected (k, n), e.g. (2, 8)")
        shard = (int(shard[0]), int(shard[1]))
    callback, close = _progress(progress)
    out_s = os.fspath(out) if out is not None else None
    try:
        raw = _nrfl.run_sweep(
            kind,
            text,
            sets + _overrides(None, overrides),
            out=out_s,
            shard=shard,
            threads=threads,
            resume=resume,
            force=force,
            progress=callback,
            no_batch=not batched,
        )
    finally:
        close()
    return SweepResult(raw, out_s)


def merge(
    shards: Sequence[Union[str, "os.PathLike[str]"]], out: Union[str, "os.PathLike[str]"], force: bool = False
) -> SweepResult:
    """Join shard files of one sweep into ``out``, exactly the single-run file
    (with its sidecar), as ``nrfl merge`` does; returns the merged rows, whose
    ``summary`` is what ``nrfl merge --summary`` writes."""
    out_s = os.fspath(out)
    _nrfl.merge([os.fspath(p) for p in shards], out_s, force)
    return read_samples(out_s)


def read_samples(path: Union[str, "os.PathLike[str]"]) -> SweepResult:
    """Read a samples CSV written by a sweep or a merge (its summary as ``nrfl merge --summary``)."""
    p = os.fspath(path)
    return SweepResult(_nrfl.read_samples(p), p)
