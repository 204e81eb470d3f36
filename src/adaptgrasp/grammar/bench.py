"""`adaptgrasp bench grammar`: the issue's figures for a fitted grammar (from its metrics.json) plus the frozen
encoder's time per episode, measured here."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np


def run(fit_dir, episodes: int = 30, repeats: int = 5, seed: int = 0) -> dict:
    from adaptgrasp.grammar.encoder import GrammarEncoder
    from adaptgrasp.sim.bench import machine
    from adaptgrasp.sim.task import GraspLiftEnv

    fit_dir = Path(fit_dir)
    metrics_path = fit_dir / "metrics.json"
    if not metrics_path.exists():
        raise ValueError(f"{fit_dir} holds no finished fit (no metrics.json); run `adaptgrasp grammar fit` first")
    if episodes < 1 or repeats < 1:
        raise ValueError("episodes and repeats must be >= 1")
    metrics = json.loads(metrics_path.read_text())
    encoder = GrammarEncoder.load(fit_dir / metrics["artifacts"]["latent_env"])
    env = GraspLiftEnv(start_yaw=3.14159)
    times = []
    for i in range(episodes):
        _, info = env.reset(seed=seed + i)
        encoder.encode_env(env, info)  # warm the gripper cache as an RL worker would after its first episodes
        for _ in range(repeats):
            t0 = time.perf_counter()
            encoder.encode_env(env, info)
            times.append(1e3 * (time.perf_counter() - t0))
    env.close()
    targets = metrics["targets"]
    return {
        "held_out_iou": {name.removeprefix("target_"): round(m["held_out_iou"], 4) for name, m in targets.items()},
        "gripper_held_out_iou": metrics["gripper"]["held_out_iou"],
        "e_rmse": {v: m["e_rmse"] for v, m in metrics["fusion"].items()},
        "q_error_deg": {v: m["q_error_deg"] for v, m in metrics["fusion"].items()},
        "held_out_grippers": {v: m.get("held_out_grippers") for v, m in metrics["fusion"].items()},
        "I_nce_held_out": {v: {"before": m["I_nce_held_out_before"], "after": m["I_nce_held_out_after"]}
                           for v, m in metrics["fusion"].items()},
        "condition_A": {v: m["condition_A"] for v, m in metrics["fusion"].items()},
        "encode_ms_median": float(np.median(times)),
        "encode_ms_p90": float(np.percentile(times, 90)),
        "fit_wall_s_last_invocation": metrics.get("wall_s_this_run"),
        "stage_wall_s": {name: m.get("wall_s") for name, m in
                         [*targets.items(), ("gripper", metrics["gripper"]),
                          *((f"fusion_{v}", m) for v, m in metrics["fusion"].items())]},
        "dataset_hash": metrics["dataset_hash"],
        "machine": machine(),
    }
