import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"


def _find_cli():
    """The `nrfl` binary built by `cargo build --release -p nrfl-cli` (.ci/run builds it before pytest)."""
    candidates = []
    if os.environ.get("NRFL_BIN"):
        candidates.append(Path(os.environ["NRFL_BIN"]))
    if os.environ.get("CARGO_TARGET_DIR"):
        candidates.append(Path(os.environ["CARGO_TARGET_DIR"]) / "release" / "nrfl")
    candidates.append(ROOT / "target" / "release" / "nrfl")
    for c in candidates:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    return None


@pytest.fixture(scope="session")
def cli():
    """Runs the real `nrfl` binary; returns (returncode, stdout, stderr)."""
    exe = _find_cli()
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("target/release/nrfl is missing: .ci/run builds it with `cargo build --release -p nrfl-cli`")
        pytest.skip("the nrfl binary is not built (cargo build --release -p nrfl-cli, or set NRFL_BIN)")

    def run(*args, check=True, cwd=None):
        p = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, cwd=cwd)
        if check and p.returncode != 0:
            raise AssertionError(f"nrfl {' '.join(map(str, args))} failed ({p.returncode}): {p.stderr}")
        return p

    return run


@pytest.fixture
def scenario():
    return lambda name: SCENARIOS / name
