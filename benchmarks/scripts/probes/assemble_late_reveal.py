"""Assemble benchmarks/results/space_probes/late_reveal.json (issue 53) from late_reveal.py's run, reveal.py's lines
and the seed-0 evaluations of the space task (latent_env, latent and the original latent_hist on its estimate)."""
import json
from pathlib import Path

import numpy as np

from adaptgrasp.evaluation.robustness import load_eval, paired_difference
from adaptgrasp.sim.bench import machine

L, E = "outputs/late_reveal", "outputs/space_h30"


def successes(folder: str) -> dict:
    return {(r["cell"], r["seed"]): float(r["success"]) for r in load_eval(folder)["records"]}


def main() -> None:
    est, lat, env = (successes(f) for f in (f"{L}/estimated", f"{E}/evals/latent", f"{E}/evals/latent_env"))
    keys = sorted(set(est) & set(lat) & set(env))
    a, b, c = (np.array([d[k] for k in keys]) for d in (est, lat, env))
    rng = np.random.default_rng(0)
    boots = []
    for _ in range(2000):
        i = rng.integers(0, len(keys), len(keys))
        boots.append((a[i].mean() - b[i].mean()) / (c[i].mean() - b[i].mean()))
    gap = (a.mean() - b.mean()) / (c.mean() - b.mean())
    reveal = [json.loads(line) for line in Path(f"{L}/reveal.jsonl").read_text().splitlines()]
    at16 = next(r["success"] for r in reveal if r["reveal_step"] == 16)
    original = f"{E}/evals_more/latent_hist_estimated"
    versus = paired_difference([load_eval(f"{L}/estimated")], [load_eval(original)])
    result = {
        "what": "issue 53: latent_hist's phase 1 trained with e revealed late (e = 0 before control step 16, the true "
                "e from it; the space preset's settings on GraspLiftSpace-v0, seed 0, 300k steps), then RMA's phase 2 "
                "with the same reveal, on the 1,000 held-out episodes of space_adaptation_seed0.json",
        "date": "2026-12-25", "machine": machine(),
        "commands": [
            ("python benchmarks/scripts/probes/late_reveal.py outputs/late_reveal/k16_seed0 --reveal-step 16   "
             "(1 torch thread, beside two other runs; 108 min)"),
            "python benchmarks/scripts/probes/reveal.py outputs/late_reveal/k16_seed0 --episodes 1000 --steps 16 0 8 12 99",
            "python benchmarks/scripts/probes/late_reveal.py outputs/late_reveal/k16_seed0 --reveal-step 16 --phase2",
            ("python benchmarks/scripts/probes/late_reveal.py outputs/late_reveal/k16_seed0 --reveal-step 16 "
             "--evaluate outputs/late_reveal/estimated"),
            "python benchmarks/scripts/probes/assemble_late_reveal.py",
        ],
        "baselines": {"latent_env": round(c.mean(), 4), "latent": round(b.mean(), 4), "episodes": len(keys)},
        "perfect_estimate_from_step": {str(r["reveal_step"]): {"success": r["success"], "outcomes": r["outcomes"]}
                                       for r in reveal},
        "gap_recovered_perfect_estimate_from_step_16": round((at16 - b.mean()) / (c.mean() - b.mean()), 4),
        "original_policy_perfect_estimate_from_step": {"0": 0.867, "8": 0.888, "12": 0.774, "16": 0.691,
                                                       "never": 0.660, "source": "space_probes/reveal.txt"},
        "on_its_module_estimate": {"success": round(a.mean(), 4), "gap_recovered": round(gap, 4),
                                   "gap_recovered_ci": [round(float(v), 4) for v in np.percentile(boots, [2.5, 97.5])]},
        "minus_the_original_latent_hist_on_its_estimate": {"difference": round(versus["difference"], 4),
                                                          "ci95": [round(v, 4) for v in versus["ci95"]]},
        "phase2_iterations": json.loads(Path(f"{L}/k16_seed0/adaptation/adapt.json").read_text())["iterations"],
    }
    with open("benchmarks/results/space_probes/late_reveal.json", "w") as f:
        f.write(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: result[k] for k in ("gap_recovered_perfect_estimate_from_step_16", "on_its_module_estimate",
                                             "minus_the_original_latent_hist_on_its_estimate")}))


if __name__ == "__main__":
    main()
