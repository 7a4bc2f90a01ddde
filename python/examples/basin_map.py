"""A basin map from ``nrfl.sweep`` with matplotlib: outcomes of a 2-D sweep as
colours (PNG, Agg backend).

    python python/examples/basin_map.py [SCENARIO] [--n 6561] [--out basin.png]

The default is ``scenarios/chained-slice.toml``: the chained-form paper's controller (25) on
a slice of the chained system's initial states (x1, x2), 81 x 81 starts.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

import nrfl  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
OUTCOMES = ["converged", "singular", "horizon", "step_limit", "left_domain", "non_finite",
            "switch_limit", "chattering", "solver_failure", "input_limit", "invalid"]
COLOURS = ["#2ca02c", "#d62728", "#ff7f0e", "#9467bd", "#8c564b", "#7f7f7f", "#e377c2", "#bcbd22", "#17becf", "#aec7e8", "#000000"]


def basin_map(scenario: str, n: int, out: Path) -> nrfl.SweepResult:
    r = nrfl.sweep(scenario, n=n)
    xa, ya = r.axes[:2]
    x, y = r[xa], r[ya]
    code = np.array([OUTCOMES.index(o) for o in r["outcome"]])
    fig, ax = plt.subplots(figsize=(7, 5), dpi=120)
    cmap = ListedColormap(COLOURS)
    m = int(round(np.sqrt(r.n)))
    if m * m == r.n and len(r.axes) == 2:
        # a grid: sample a + b m sits at (x_a, y_b), the first axis fastest
        extent = [x.min(), x.max(), y.min(), y.max()]
        ax.imshow(code.reshape(m, m), origin="lower", extent=extent, aspect="auto", cmap=cmap,
                  vmin=-0.5, vmax=len(OUTCOMES) - 0.5, interpolation="nearest")
        if "in_w" in r and r["in_w"].any():
            ax.contour(x.reshape(m, m), y.reshape(m, m), r["in_w"].reshape(m, m).astype(float), levels=[0.5],
                       colors="k", linewidths=1.0)
            ax.plot([], [], c="k", label="boundary of W (certified)")
    else:
        ax.scatter(x, y, c=code, cmap=cmap, vmin=-0.5, vmax=len(OUTCOMES) - 0.5, s=6, linewidths=0)
    present = [o for o in OUTCOMES if (r["outcome"] == o).any()]
    for o in present:
        ax.scatter([], [], c=COLOURS[OUTCOMES.index(o)], marker="s", label=f"{o} ({(r['outcome'] == o).sum()})")
    s = r.summary
    ax.set(xlabel=xa, ylabel=ya, title=f"{Path(scenario).stem}: basin {s['basin_fraction']:.3f} "
           f"[{s['basin_wilson95'][0]:.3f}, {s['basin_wilson95'][1]:.3f}] of {r.n}")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "chained-slice.toml"))
    ap.add_argument("--n", type=int, default=6561, help="grid points (m^2; default 81 x 81)")
    ap.add_argument("--out", type=Path, default=Path("basin.png"))
    args = ap.parse_args()
    r = basin_map(args.scenario, args.n, args.out)
    print(f"{r.n} samples, basin {r.basin_fraction:.4f}, outcomes {r.summary['outcomes']}: {args.out}")


if __name__ == "__main__":
    main()
