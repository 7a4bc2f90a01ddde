#!/usr/bin/env python3
"""A mutation fuzzer for the `nrfl` command line, independent of the one in
the test suite (crates/cli/tests/fuzz.rs): that one mutates parsed TOML
values; this one mutates scenario *text* and `--set` arguments, and drives
every command (simulate, check, sweep, replay, merge) with the output traps
a user can set: existing outputs without --force, an output equal to an
input, shards of different sweeps, torn shards.

    python3 scripts/fuzz_cli.py --cases 1200 --bin target/release/nrfl

It asserts, for every case:
  * no panic, exit code 0, 1 or 2, and an end within --timeout seconds;
  * exit 2: exactly one line on stderr, `error: ...`, naming a key
    (`plant.d3`), a flag (`--out`) or a path;
  * exit 0: no NaN or infinity written (CSV fields, JSON values);
  * an existing output without --force is refused and left byte-identical;
    an input named as an output is never modified;
  * `merge` refuses shards of different sweeps, torn shards and gaps.
Python 3.9+ standard library only. Exit 0 when no case failed.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

HOSTILE = [
    "0", "-0", "-1", "1e308", "-1e308", "1e400", "-1e400", "1e-320", "nan", "inf", "-inf",
    "18446744073709551616", "9223372036854775807", "-9223372036854775808", "100000000000",
    "2.5", "true", '"abc"', "abc", '""', "[]", "[0]", "[[0.0],[0.0,0.0]]", "[1,2,3]",
    "[1e308,1e308,1e308,1e308,1e308,1e308]", "[nan,0,0,0,0,0]", "{}", "{a = 1}",
    "[" + ",".join(["1"] * 100) + "]", '"dop853"', '"rk4"', '"grid"', '"sobol"', "1e-9", "1e9",
]


def leaves(table: dict, prefix: tuple = ()) -> list[str]:
    out = []
    for k, v in table.items():
        if isinstance(v, dict):
            out += leaves(v, prefix + (k,))
        else:
            out.append(".".join(prefix + (k,)))
    return out


def lookup(table: dict, dotted: str):
    for part in dotted.split("."):
        table = table[part]
    return table


def perturb(v, rng: random.Random) -> str:
    """A nearby value of the same shape, as TOML text."""
    if isinstance(v, list):
        return "[" + ",".join(perturb(x, rng) for x in v) + "]"
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return json.dumps(v) if isinstance(v, str) else str(v).lower()
    op = rng.randrange(4)
    if isinstance(v, int):
        return str(max(0, v + rng.choice([-1, 1, v, -v // 2])) if op else v * 2)
    x = [v * rng.uniform(0.5, 2.0), -v, v + rng.uniform(-1, 1), v * 10.0][op]
    return repr(float(x))


def typo(key: str, rng: random.Random) -> str:
    parts = key.split(".")
    i = rng.randrange(len(parts))
    w = parts[i]
    j = rng.randrange(len(w) + 1)
    parts[i] = rng.choice([w[:j] + "x" + w[j:], w[:j] + w[j + 1:] or "z", w.upper()])
    return ".".join(parts)


def mutate_text(text: str, rng: random.Random) -> str:
    lines = text.splitlines(keepends=True)
    op = rng.randrange(5)
    if op == 0 and lines:  # drop a line
        del lines[rng.randrange(len(lines))]
    elif op == 1 and lines:  # duplicate a line (a duplicate key or table)
        i = rng.randrange(len(lines))
        lines.insert(i, lines[i])
    elif op == 2 and len(lines) > 1:  # swap two lines (keys into other tables)
        i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
    elif op == 3:  # truncate
        s = "".join(lines)
        return s[: rng.randrange(len(s) + 1)]
    else:  # one character changed
        s = "".join(lines)
        if s:
            i = rng.randrange(len(s))
            s = s[:i] + rng.choice("=[]{}\",.#0-9ae\n") + s[i + 1:]
        return s
    return "".join(lines)


NAMES_SOMETHING = re.compile(r"`[^`]+`|--[a-z]|/|\b(plant|controller|initial|sim|sweep)\b")
NON_FINITE_CSV = re.compile(r"(^|,)(NaN|nan|inf|-inf|infinity)(,|$)", re.I)


def json_non_finite(text: str) -> bool:
    bad = False

    def constant(c):
        nonlocal bad
        bad = True
        return 0.0

    try:
        json.loads(text, parse_constant=constant)
    except ValueError:
        return True
    return bad


class Case:
    def __init__(self, n: int, args, scenarios, sweepable):
        self.n = n
        self.rng = random.Random(0xF0CC + n * 7919)
        self.args = args
        self.scenarios = scenarios
        self.sweepable = sweepable
        self.dir = Path(args.work) / f"c{n}"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.notes: list[str] = []
        self.codes: list[str] = []

    def run(self, argv: list[str]) -> tuple[int | None, str, float]:
        t0 = time.monotonic()
        try:
            p = subprocess.run([self.args.bin] + argv, capture_output=True, text=True, timeout=self.args.timeout,
                               cwd=self.dir, env={**os.environ, "RUST_BACKTRACE": "0"})
            self.codes.append(f"{argv[0]}:{p.returncode}")
            return p.returncode, p.stderr, time.monotonic() - t0
        except subprocess.TimeoutExpired:
            return None, "", time.monotonic() - t0

    def check_exit(self, what: str, code, err: str, took: float) -> bool:
        if code is None:
            self.notes.append(f"{what}: no exit after {took:.0f} s (hang)")
            return False
        if "panicked" in err or code not in (0, 1, 2):
            self.notes.append(f"{what}: exit {code}, {err.strip()[:300]}")
            return False
        if code == 2:
            lines = err.strip().splitlines()
            if len(lines) != 1 or not lines[0].startswith("error: "):
                self.notes.append(f"{what}: not one error line: {err.strip()[:300]!r}")
                return False
            if not NAMES_SOMETHING.search(lines[0]):
                self.notes.append(f"{what}: error names no key or path: {lines[0][:300]}")
                return False
        return True

    def check_outputs(self, what: str, files: list[Path]):
        for f in files:
            if not f.exists() or f.suffix not in (".csv", ".json"):
                continue
            text = f.read_text(errors="replace")
            if f.suffix == ".csv" and any(NON_FINITE_CSV.search(l) for l in text.splitlines()):
                self.notes.append(f"{what}: {f.name} holds NaN or inf")
            if f.suffix == ".json" and text.strip() and json_non_finite(text):
                self.notes.append(f"{what}: {f.name} holds NaN/inf or is not JSON")

    def scenario(self, pool) -> tuple[Path, list[str], str]:
        """A mutated scenario file and --set list."""
        src = self.rng.choice(pool)
        text = src.read_text()
        sets = ["sim.max_steps=2000", "sim.t_end=2"]  # bounded runs (the 4-link law costs ~3 ms per rhs); a mutation may undo this
        label = src.name
        table = tomllib.loads(text)
        if "sweep" in table:
            sets.append(f"sweep.n={self.rng.choice([1, 4, 9, 16, 25])}")
        keys = leaves(table)
        numeric = [k for k in keys if k not in ("sweep.n", "sweep.chunk") and isinstance(lookup(table, k), (int, float, list)) and not isinstance(lookup(table, k), bool)]
        for _ in range(1 + self.rng.randrange(3)):
            r = self.rng.random()
            if r < 0.4 and numeric:
                # a plausible value: the shipped one scaled, sign-flipped or shifted (runs that go deep)
                k = self.rng.choice(numeric)
                sets.append(f"{k}={perturb(lookup(table, k), self.rng)}")
            elif r < 0.5:
                text = mutate_text(text, self.rng)
                label += " [text mutated]"
            elif r < 0.6:
                k = typo(self.rng.choice(keys), self.rng)
                sets.append(f"{k}={self.rng.choice(HOSTILE)}")
            else:
                k = self.rng.choice(keys + ["sim.method", "sim.output_dt", "sim.input_limit", "sim.h", "controller.model.d3",
                                            "sweep.refine", "sweep.chunk", "sweep.seed", "sweep.sampler", "initial.qdot"])
                sets.append(f"{k}={self.rng.choice(HOSTILE)}")
        path = self.dir / "s.toml"
        path.write_text(text)
        return path, sets, label

    def execute(self):
        command = self.rng.choice(["simulate"] * 3 + ["check", "sweep", "sweep", "replay", "merge", "trap"])
        if command == "merge":
            return self.merge()
        if command == "trap":
            return self.trap()
        pool = self.sweepable if command in ("sweep", "replay") else self.scenarios
        scen, sets, label = self.scenario(pool)
        before = scen.read_bytes()
        setargs = sum((["--set", s] for s in sets), [])
        what = f"case {self.n}: {command} {label} {sets[2:]}"
        outs = [self.dir / "o.csv", self.dir / "o.json"]
        if command == "simulate":
            argv = ["simulate", str(scen), *setargs, "--out", str(outs[0]), "--summary", str(outs[1])]
            if self.rng.random() < 0.2:
                argv += ["--plot", str(self.dir / "o.png")]
        elif command == "check":
            argv = ["check", str(scen), *setargs]
        elif command == "sweep":
            argv = ["sweep", str(scen), *setargs, "--quiet", "--threads", "1", "--out", str(outs[0]), "--summary", str(outs[1])]
            if self.rng.random() < 0.3:
                argv += ["--map", str(self.dir / "o.png")]
        else:
            # a clean small sweep first, then replay of a (sometimes absurd) index
            src = self.dir / "r.csv"
            code, err, took = self.run(["sweep", str(scen), *setargs, "--quiet", "--threads", "1", "--out", str(src)])
            if not self.check_exit(what + " (sweep for replay)", code, err, took) or code != 0:
                return self.notes
            idx = self.rng.choice(["0", "3", "-1", "99999999999999999999", "abc", "1e3"])
            argv = ["replay", str(src), idx, "--out", str(outs[0]), "--summary", str(outs[1])]
        code, err, took = self.run(argv)
        self.check_exit(what, code, err, took)
        if code == 0:
            self.check_outputs(what, outs)
        if scen.read_bytes() != before:
            self.notes.append(f"{what}: the scenario file was modified")
        return self.notes

    def trap(self):
        """Outputs that exist (no --force) or that are inputs: refused, untouched."""
        scen, sets, label = self.scenario(self.sweepable)
        setargs = sum((["--set", s] for s in sets[:3]), [])  # an unmutated run: the trap is the point
        sentinel = b"do not overwrite\n"
        victim = self.dir / "keep.csv"
        victim.write_bytes(sentinel)
        command = self.rng.choice(["simulate", "sweep"])
        flag = self.rng.choice(["--out", "--summary"] + (["--plot"] if command == "simulate" else ["--map"]))
        target = self.rng.choice([victim, scen])
        before = target.read_bytes()
        other = {"--out": self.dir / "x.csv", "--summary": self.dir / "x.json"}
        argv = [command, str(scen), *setargs]
        if command == "sweep":
            argv += ["--quiet", "--threads", "1"]
        for f in ("--out", "--summary"):
            if f != flag:
                argv += [f, str(other[f])]
        argv += [flag, str(target)]
        what = f"case {self.n}: trap {command} {flag} {'the scenario' if target == scen else 'an existing file'}"
        code, err, took = self.run(argv)
        self.check_exit(what, code, err, took)
        if code != 2:
            self.notes.append(f"{what}: accepted (exit {code})")
        if target.read_bytes() != before:
            self.notes.append(f"{what}: {target.name} was overwritten")
        return self.notes

    def merge(self):
        """Shards of one sweep merge; mixed, torn, gapped or duplicated ones are refused."""
        scen, sets, label = self.scenario(self.sweepable)
        setargs = sum((["--set", s] for s in sets[:3]), [])
        n = self.rng.choice([2, 3, 4])
        shards = [self.dir / f"sh{k}.csv" for k in range(1, n + 1)]
        for k, p in enumerate(shards, 1):
            extra = ["--set", "sim.rtol=1e-7"] if k == n and self.rng.random() < 0.5 else []
            code, err, took = self.run(["sweep", str(scen), *setargs, *extra, "--quiet", "--threads", "1",
                                        "--shard", f"{k}/{n}", "--out", str(p)])
            if not self.check_exit(f"case {self.n}: shard {k}", code, err, took) or code != 0:
                return self.notes
        mixed = bool(extra)
        fault = self.rng.choice(["none", "torn", "gap", "dup", "missing_last"] if not mixed else ["none"])
        inputs = list(shards)
        if fault == "torn":
            b = shards[-1].read_bytes()
            if b.count(b"\n") > 1:
                shards[-1].write_bytes(b[: len(b) - 1 - self.rng.randrange(max(1, min(8, len(b) - 1)))])
            else:
                fault = "none"
        elif fault == "gap" and n > 2:
            inputs = [shards[0], shards[2]] + shards[3:]
        elif fault == "dup":
            inputs = inputs + [shards[0]]
        elif fault == "missing_last":
            inputs = shards[:-1]
        else:
            fault = "none" if not mixed else "mixed"
        self.rng.shuffle(inputs)
        rows = [len(p.read_text().splitlines()) - 1 for p in inputs]
        # a shard without rows cannot make a gap or a duplicate
        if fault in ("gap", "dup", "missing_last") and (0 in rows):
            return self.notes
        out = self.dir / "merged.csv"
        if out.exists():
            out.unlink()
        code, err, took = self.run(["merge", *map(str, inputs), "--out", str(out)])
        what = f"case {self.n}: merge {label} {n} shards, fault {fault}"
        self.check_exit(what, code, err, took)
        if fault == "none":
            if code != 0:
                self.notes.append(f"{what}: refused: {err.strip()}")
        elif code != 2 or out.exists():
            self.notes.append(f"{what}: accepted (exit {code})")
        return self.notes


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=1200)
    ap.add_argument("--bin", default=str(ROOT / "target" / "release" / "nrfl"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--work", default=None)
    args = ap.parse_args()
    if not Path(args.bin).exists():
        print(f"no nrfl binary at {args.bin}: cargo build --release -p nrfl-cli", file=sys.stderr)
        return 2
    work = Path(args.work or tempfile.mkdtemp(prefix="nrfl-fuzz-cli-"))
    args.work = str(work)
    scenarios = sorted((ROOT / "scenarios").glob("*.toml"))
    sweepable = [p for p in scenarios if "[sweep]" in p.read_text()]
    t0 = time.monotonic()
    failures: list[str] = []
    counts: dict[str, int] = {}
    exits: dict[str, int] = {}

    def one(n):
        c = Case(n, args, scenarios, sweepable)
        notes = c.execute()
        shutil.rmtree(c.dir, ignore_errors=True)
        return notes, c.codes

    with ThreadPoolExecutor(args.jobs) as pool:
        for n, (notes, codes) in enumerate(pool.map(one, range(args.cases))):
            failures += notes
            for c in codes:
                exits[c] = exits.get(c, 0) + 1
            if (n + 1) % 100 == 0:
                print(f"{n + 1} cases, {len(failures)} failures, {time.monotonic() - t0:.0f} s", flush=True)
    for f in failures:
        kind = re.sub(r"case \d+: ", "", f).split(":")[0].split(" ")[0]
        counts[kind] = counts.get(kind, 0) + 1
    print("\n".join(failures))
    print("runs by command and exit code:", dict(sorted(exits.items())))
    print(f"{args.cases} cases in {time.monotonic() - t0:.0f} s: {len(failures)} failures {counts}")
    shutil.rmtree(work, ignore_errors=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
