"""The scripted oracle on a study's evaluation episodes, beside the policies' scores there. Prints JSON.

What can a policy reach in each cell? The oracle (`adaptgrasp.sim.scripted`, privileged state) runs every [[eval]]
entry of a study file on the same seeds and forced physics as `adaptgrasp eval`, in both modes: `fixed` lifts at
full speed, `adaptive` slows its lift when the grip ratio read from e is low. Where a study folder already holds
evaluations, each cell also gets the policies' mean success over the runs, so the gap to the ceiling is one column.
Entries that shift what the policy sees (e noise or claims, camera, images) are skipped: the oracle reads the true
state, so they do not apply to it.

    python benchmarks/scripts/oracle_ceiling.py benchmarks/studies/default_arm_300k.toml [--only NAME ...]
"""

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from adaptgrasp.evaluation.evaluate import EvalSpec
from adaptgrasp.learning.config import TrainConfig
from adaptgrasp.sim.bench import machine
from adaptgrasp.sim.scripted import ScriptedController
from adaptgrasp.sim.task import GraspLiftEnv
from adaptgrasp.study import load_study

OBSERVATION_SHIFTS = ("e_noise", "e_mode", "e_claim", "camera_jitter", "fovy", "image_noise", "resolution")


def oracle_cells(spec: EvalSpec, mode: str, task_config) -> list[dict]:
    env = GraspLiftEnv(task_config.replace(**spec.task_overrides(task_config)))
    controller = ScriptedController(mode)
    cells = []
    for forced in tqdm(spec.cells(), desc=mode, unit="cell", leave=False):
        outcomes = []
        for i in range(spec.episodes):
            env.reset(seed=spec.seed + i, options={"physics": forced} if forced else None)
            controller.reset(env)
            done = False
            while not done:
                _, _, terminated, truncated, info = env.step(controller.act(env))
                done = terminated or truncated
            outcomes.append(info["failure"] or "success")
        cells.append({"physics": forced, "success_rate": round(float(np.mean([o == "success" for o in outcomes])), 4),
                      "failures": {k: outcomes.count(k) for k in sorted(set(outcomes) - {"success"})}})
    env.close()
    return cells


def policy_cells(folder: Path) -> tuple[list[float] | None, list[str]]:
    """Mean success per cell over the evaluations under `folder` (one per run), and the runs' labels."""
    summaries = [json.loads(p.read_text()) for p in sorted(folder.glob("*/summary.json"))]
    if not summaries:
        return None, []
    rates = np.array([[c["success_rate"] for c in s["cells"]] for s in summaries])
    return [round(float(v), 4) for v in rates.mean(axis=0)], sorted({s["label"] for s in summaries})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("study")
    parser.add_argument("--only", nargs="+", default=None, help="names of [[eval]] entries to run (default: all)")
    args = parser.parse_args()
    study = load_study(args.study)
    specs: dict[str, tuple[EvalSpec, Path]] = {}
    for job in study["jobs"]:
        if job.kind == "eval":
            specs.setdefault(job.out.parent.name, (job.config, job.out.parent))
    unknown = sorted(set(args.only or ()) - set(specs))
    if unknown:
        parser.error(f"--only {unknown}: the study's [[eval]] names are {sorted(specs)}")
    default = EvalSpec()
    task_config = TrainConfig().task_config()
    entries = []
    for name, (spec, folder) in specs.items():
        if args.only and name not in args.only:
            continue
        shifted = [f for f in OBSERVATION_SHIFTS if getattr(spec, f) != getattr(default, f)]
        if shifted:
            entries.append({"name": name, "skipped": f"shifts what the policy sees ({shifted})"})
            continue
        oracle = {mode: oracle_cells(spec, mode, task_config) for mode in ("fixed", "adaptive")}
        policy, labels = policy_cells(folder)
        cells = []
        for c, forced in enumerate(spec.cells()):
            cells.append({"physics": forced, "episodes": spec.episodes,
                          "oracle_fixed": oracle["fixed"][c]["success_rate"],
                          "oracle_adaptive": oracle["adaptive"][c]["success_rate"],
                          "oracle_adaptive_failures": oracle["adaptive"][c]["failures"],
                          "policy_mean": policy[c] if policy else None})
        entries.append({"name": name, "policy_labels": labels, "cells": cells})
    print(json.dumps({"command": f"python benchmarks/scripts/oracle_ceiling.py {args.study}"
                      + (f" --only {' '.join(args.only)}" if args.only else ""),
                      "machine": machine(), "evaluations": entries}, indent=1))


if __name__ == "__main__":
    main()
