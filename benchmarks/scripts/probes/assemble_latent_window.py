"""Assemble benchmarks/results/space_latent_window_seed0.json: latent_window (history end to end, no e) at 300k on
the space task, seed 0, on the same 1,000 held-out episodes as latent_env, latent and latent_hist."""
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

from adaptgrasp.evaluation.robustness import load_eval, paired_difference
from adaptgrasp.sim.bench import machine

E = Path("outputs/space_h30/evals")
RUN = Path("outputs/reproduce_space/runs/latent_window_seed0")


def success(folder):
    s = load_eval(folder)["summary"]
    return {"success": s["success_rate"], "ci95": s["success_ci95"]}


def main():
    window = load_eval(E / "latent_window")
    latent, latent_env = load_eval(E / "latent"), load_eval(E / "latent_env")
    gap = json.loads(subprocess.run(
        [sys.executable, "benchmarks/scripts/gap_recovered.py", "--hist", str(E / "latent_window"),
         "--blind", str(E / "latent"), "--privileged", str(E / "latent_env")],
        check=True, capture_output=True, text=True).stdout)
    rows = list(csv_rows(RUN / "episodes.csv"))
    late = [r for r in rows if float(r["step"]) >= 270_000]
    n = len(window["records"])
    result = {
        "what": "issue 53's end-to-end history arm: latent_window ([z_0 || p_t || the 20-step window of the "
                "adaptation module's features], no e) trained 300k steps on the space task, seed 0, evaluated "
                "deterministically on the 1,000 held-out episodes of space_adaptation_seed0.json",
        "date": "2026-12-25", "machine": machine(),
        "commands": [("adaptgrasp reproduce --preset space --variants latent_window --seeds 0   (trained with 1 torch "
                     "thread beside another run)"),
                     ("adaptgrasp eval outputs/reproduce_space/runs/latent_window_seed0 --out "
                     "outputs/space_h30/evals/latent_window --episodes 1000"),
                     "python benchmarks/scripts/probes/assemble_latent_window.py"],
        "held_out": {"latent_window": success(E / "latent_window"), "latent": success(E / "latent"),
                     "latent_env": success(E / "latent_env"),
                     "latent_hist_estimated": success(Path("outputs/space_h30/evals_more/latent_hist_estimated"))},
        "latent_window_failures": {k: v / n for k, v in Counter(r["failure"] for r in window["records"]).items()},
        "latent_window_minus_latent": paired_difference([window], [latent]),
        "latent_window_minus_latent_env": paired_difference([window], [latent_env]),
        "gap_recovered": gap,
        "training_last_30k": {"episodes": len(late),
                              "success": sum(float(r["success"]) for r in late) / max(len(late), 1),
                              "failures": {k: v / len(late) for k, v in Counter(r["failure"] or "none"
                                                                                  for r in late).items()}},
    }
    Path("benchmarks/results/space_latent_window_seed0.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: result[k] for k in ("held_out", "gap_recovered")}, indent=1))


def csv_rows(path):
    import csv

    with open(path) as f:
        yield from csv.DictReader(f)


if __name__ == "__main__":
    main()
