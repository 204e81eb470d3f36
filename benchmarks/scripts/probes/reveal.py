"""When must e be known? A frozen latent_hist policy given a perfect estimate that arrives late (issue 53).

The policy sees e = 0 (the prior's centre, as `--e-mode zero`) until control step K and the true e from step K on,
for the entries named (default: all). A perfect history estimator can do no better than the K at which the physics
first shows an entry, so success against K bounds what any adaptation module can recover on this task.
Same episodes as `adaptgrasp eval RUN --episodes N` (seeds 5,000,000 + i). JSON lines on stdout, one per K.

    python benchmarks/scripts/probes/reveal.py RUN --episodes 1000 --steps 0 5 10 15 20 99 [--entries mass_scale]
"""
import argparse
import json

import numpy as np
import torch

from adaptgrasp.evaluation.evaluate import EvalSpec, run_episodes
from adaptgrasp.learning.adapt import HistoryWindow
from adaptgrasp.learning.runs import load_policy, read_config
from adaptgrasp.learning.variants import ContextShift, make_variant_env, run_env_kwargs


class RevealAt(HistoryWindow):
    """e = 0 before step `at`, the true e (in `entries`) from it on; the window only counts the steps."""

    def __init__(self, env, at: int, entries: np.ndarray):
        super().__init__(env)
        self.observation_space = env.observation_space
        self.at, self.entries, self.t = at, entries, 0

    def reset(self, **kwargs):
        self.t = -1
        return super().reset(**kwargs)

    def _observe(self, obs, info, window):
        self.t += 1
        true = np.asarray(info.get("e_true", info["e"]), np.float32)
        seen = np.where(self.entries & (self.t >= self.at), true, 0.0).astype(np.float32)
        return {**obs, "e": seen}, {**info, "e_true": true, "e": seen.copy()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--steps", type=int, nargs="+", default=[0, 5, 10, 15, 20, 99])
    parser.add_argument("--entries", nargs="*", default=[])
    args = parser.parse_args()
    config = read_config(args.run)
    names = config.task_config().physics_ranges.names
    unknown = [n for n in args.entries if n not in names]
    if unknown:
        raise SystemExit(f"--entries {unknown}: accepted {list(names)}")
    mask = np.array([not args.entries or n in args.entries for n in names])
    torch.set_num_threads(1)  # one observation at a time, beside training runs
    policy = load_policy(args.run)
    spec = EvalSpec(episodes=args.episodes)
    for at in args.steps:
        def inner(env, at=at):
            return RevealAt(ContextShift(env, noise=0.0, mode="true", seed=spec.seed), at, mask)

        env = make_variant_env(**run_env_kwargs(config), inner=inner)
        records = run_episodes(policy, env, spec)
        env.close()
        outcomes = {}
        for r in records:
            outcomes[r["failure"]] = outcomes.get(r["failure"], 0) + 1
        print(json.dumps({"reveal_step": at, "entries": args.entries or "all", "episodes": len(records),
                          "success": round(float(np.mean([r["success"] for r in records])), 4),
                          "outcomes": dict(sorted(outcomes.items()))}), flush=True)


if __name__ == "__main__":
    main()
