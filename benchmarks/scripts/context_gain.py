"""Where knowing e pays, from held-out evaluations of two arms on the same episodes (say latent_env and latent on the
space task): the paired difference A - B overall and per seed, its heatmap over gravity x mu_obj (and the table over
gravity x mass_scale), the failure classes per gravity regime of each arm, and, given A's evaluations with another
episode's e (`eval --e-mode stale`), how much A drops when its e is wrong. JSON, and a figure.

    python benchmarks/scripts/context_gain.py --a EVAL... --b EVAL... [--a-shuffled EVAL...] [--figure PNG]
"""

import argparse
import itertools
import json
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from adaptgrasp.evaluation.robustness import load_eval, paired_difference
from adaptgrasp.metrics import bootstrap_ci
from adaptgrasp.sim.bench import machine

GRAVITY_EDGES = (-9.81, -3.0, -1.0, -0.3, -0.1)
"""|g| regimes: Earth to Mars, Mars to the Moon's neighbourhood, below the Moon, small bodies."""
MU_OBJ_EDGES = (0.05, 0.2, 0.5, 1.2)
MASS_EDGES = (0.2, 0.6, 1.7, 5.0)


def _bin(value: float, edges) -> int:
    """The bin of ascending `edges` that holds value (the outer bins take what lies beyond)."""
    return int(np.searchsorted(edges[1:-1], value, side="right"))


def _labels(edges) -> list[str]:
    return [f"{a:g}..{b:g}" for a, b in itertools.pairwise(edges)]


def _by_episode(evals: list[dict]) -> dict:
    """(cell, seed) -> [records over the seeds' evaluations]."""
    table = defaultdict(list)
    for e in evals:
        for r in e["records"]:
            table[(r["cell"], r["seed"])].append(r)
    return table


def _grid(a: dict, b: dict, first: tuple[str, tuple], second: tuple[str, tuple]) -> dict:
    (name_x, edges_x), (name_y, edges_y) = first, second
    cells = defaultdict(list)
    for key in sorted(set(a) & set(b)):
        physics = a[key][0]["physics"]
        i, j = _bin(physics[name_x], edges_x), _bin(physics[name_y], edges_y)
        cells[(i, j)].append(np.mean([r["success"] for r in a[key]]) - np.mean([r["success"] for r in b[key]]))
    table = [[None] * (len(edges_y) - 1) for _ in range(len(edges_x) - 1)]
    for (i, j), diffs in cells.items():
        low, high = bootstrap_ci(diffs)
        table[i][j] = {"difference": round(float(np.mean(diffs)), 4), "ci95": [round(low, 4), round(high, 4)],
                       "episodes": len(diffs)}
    return {"rows": name_x, "row_bins": _labels(edges_x), "columns": name_y, "column_bins": _labels(edges_y),
            "cells": table}


def _failures_by_gravity(evals: list[dict]) -> dict:
    counts = defaultdict(Counter)
    for e in evals:
        for r in e["records"]:
            counts[_labels(GRAVITY_EDGES)[_bin(r["physics"]["gravity_z"], GRAVITY_EDGES)]][r["failure"]] += 1
    return {g: {k: round(v / sum(c.values()), 4) for k, v in sorted(c.items())} | {"episodes": sum(c.values())}
            for g, c in sorted(counts.items(), key=lambda kv: _labels(GRAVITY_EDGES).index(kv[0]))}


def _figure(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = result["by_gravity_mu_obj"]
    values = np.array([[np.nan if c is None else c["difference"] for c in row] for row in grid["cells"]])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), gridspec_kw={"width_ratios": [1.1, 1, 1]})
    ax = axes[0]
    limit = max(0.05, np.nanmax(np.abs(values)))
    image = ax.imshow(values, cmap="RdBu", vmin=-limit, vmax=limit)
    for (i, j), v in np.ndenumerate(values):
        if np.isfinite(v):
            ax.text(j, i, f"{v:+.2f}\n({grid['cells'][i][j]['episodes']})", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(grid["column_bins"])), grid["column_bins"])
    ax.set_yticks(range(len(grid["row_bins"])), grid["row_bins"])
    ax.set_xlabel("mu_obj"), ax.set_ylabel("gravity_z (m/s^2)")
    ax.set_title(f"success {result['a_label']} - {result['b_label']}", fontsize=9)
    fig.colorbar(image, ax=ax, shrink=0.8)
    tables = [result[f"failures_by_gravity_{side}"] for side in ("a", "b")]
    outcomes = ["none"] + sorted({k for t in tables for row in t.values() for k in row} - {"none", "episodes"})
    for ax, side, table in zip(axes[1:], ("a", "b"), tables):  # one colour per outcome in both panels
        regimes = list(table)
        bottom = np.zeros(len(regimes))
        for k, outcome in enumerate(outcomes):
            heights = np.array([table[g].get(outcome, 0.0) for g in regimes])
            ax.bar(range(len(regimes)), heights, bottom=bottom, color=plt.get_cmap("tab10")(k),
                   label="success" if outcome == "none" else outcome)
            bottom += heights
        ax.set_xticks(range(len(regimes)), regimes, fontsize=8)
        ax.set_xlabel("gravity_z (m/s^2)")
        ax.set_title(f"outcomes of {result[f'{side}_label']}", fontsize=9)
    axes[1].set_ylabel("fraction of episodes")
    axes[2].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--a", nargs="+", type=Path, required=True, help="evaluations of arm A (one per seed)")
    parser.add_argument("--b", nargs="+", type=Path, required=True, help="evaluations of arm B, same episodes")
    parser.add_argument("--a-shuffled", nargs="*", type=Path, default=[],
                        help="A's evaluations with another episode's e (eval --e-mode stale), same episodes")
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()
    evals_a, evals_b = [load_eval(d) for d in args.a], [load_eval(d) for d in args.b]
    a, b = _by_episode(evals_a), _by_episode(evals_b)
    per_seed = {}
    for ea in evals_a:
        for eb in evals_b:
            if ea["seed"] == eb["seed"]:
                per_seed[str(ea["seed"])] = paired_difference([ea], [eb])
    result = {
        "a_label": evals_a[0]["variant"], "b_label": evals_b[0]["variant"],
        "a": [str(d) for d in args.a], "b": [str(d) for d in args.b],
        "a_success": [round(float(e["summary"]["success_rate"]), 4) for e in evals_a],
        "b_success": [round(float(e["summary"]["success_rate"]), 4) for e in evals_b],
        "paired": paired_difference(evals_a, evals_b), "paired_per_seed": per_seed,
        "by_gravity_mu_obj": _grid(a, b, ("gravity_z", GRAVITY_EDGES), ("mu_obj", MU_OBJ_EDGES)),
        "by_gravity_mass_scale": _grid(a, b, ("gravity_z", GRAVITY_EDGES), ("mass_scale", MASS_EDGES)),
        "failures_by_gravity_a": _failures_by_gravity(evals_a),
        "failures_by_gravity_b": _failures_by_gravity(evals_b),
        "machine": machine(),
    }
    if args.a_shuffled:
        shuffled = [load_eval(d) for d in args.a_shuffled]
        result["a_shuffled"] = [str(d) for d in args.a_shuffled]
        result["shuffled_e_drop"] = paired_difference(evals_a, shuffled)
    if args.figure is not None:
        _figure(result, args.figure)
        result["figure"] = args.figure.name
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
