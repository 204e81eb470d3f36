"""How much of the gap between a memoryless e-blind policy and a privileged one an adaptation module recovers
(issue 53): gap_recovered = (S_hist - S_blind) / (S_privileged - S_blind), from held-out evaluations of the three arms
on the same episodes (`adaptgrasp eval`, several seeds per arm averaged per episode), with a paired bootstrap 95 %
interval (the episodes resampled together for all three arms). JSON on stdout.

    python benchmarks/scripts/gap_recovered.py --hist EVAL... --blind EVAL... --privileged EVAL...

Under a drifting context (`eval --drift`) the same ratio is what the estimate recovers of what a stale e loses:
--hist the `--e-mode estimated` evaluation, --blind `--e-mode reset` (e read at the reset), --privileged
`--e-mode true` (e read at every step), all three of one policy on the same episodes.
"""

import argparse
import json
from collections import defaultdict

import numpy as np

from adaptgrasp.evaluation.robustness import load_eval
from adaptgrasp.sim.bench import machine

RESAMPLES = 10_000


def _by_episode(folders: list[str]) -> dict:
    """(cell, episode seed) -> success averaged over the arm's evaluations (its seeds)."""
    table = defaultdict(list)
    for folder in folders:
        for r in load_eval(folder)["records"]:
            table[(r["cell"], r["seed"])].append(float(r["success"]))
    return {k: float(np.mean(v)) for k, v in table.items()}


def gap_recovered(hist: list[str], blind: list[str], privileged: list[str], seed: int = 0) -> dict:
    arms = {name: _by_episode(folders) for name, folders in
            (("hist", hist), ("blind", blind), ("privileged", privileged))}
    keys = sorted(set.intersection(*(set(a) for a in arms.values())))
    if not keys:
        raise SystemExit("gap_recovered: the three arms share no episode (same cells and episode seeds needed)")
    h, b, p = (np.array([arms[n][k] for k in keys]) for n in ("hist", "blind", "privileged"))

    def ratio(idx):
        return (h[idx].mean() - b[idx].mean()) / (p[idx].mean() - b[idx].mean())

    gap = p.mean() - b.mean()
    resamples = np.random.default_rng(seed).integers(len(keys), size=(RESAMPLES, len(keys)))
    ratios = np.array([ratio(idx) for idx in resamples])
    ratios = ratios[np.isfinite(ratios)]
    return {"episodes": len(keys), "success": {"hist": round(float(h.mean()), 4), "blind": round(float(b.mean()), 4),
                                               "privileged": round(float(p.mean()), 4)},
            "gap": round(float(gap), 4),
            "gap_recovered": round(float(ratio(np.arange(len(keys)))), 4) if gap else None,
            "gap_recovered_ci": [round(float(np.quantile(ratios, q)), 4) for q in (0.025, 0.975)],
            "evaluations": {"hist": hist, "blind": blind, "privileged": privileged}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hist", nargs="+", required=True, help="evaluations of the adapted policy (estimated e)")
    parser.add_argument("--blind", nargs="+", required=True, help="evaluations of the e-blind memoryless policy")
    parser.add_argument("--privileged", nargs="+", required=True, help="evaluations of the privileged policy")
    args = parser.parse_args()
    result = gap_recovered(args.hist, args.blind, args.privileged)
    print(json.dumps({**result, "machine": machine()}, indent=1))


if __name__ == "__main__":
    main()
