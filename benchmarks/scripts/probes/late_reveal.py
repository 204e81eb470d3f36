"""Can a policy squeeze after it knows? latent_hist's phase 1 trained with e revealed late (issue 53).

The reveal probe (`reveal.py`) showed the phase-1 policy commits its squeeze at the closing (steps 8-12), before the
lift shows the mass, so a perfect estimate from the lift recovers only 0.54 of the gap. This trains the same phase 1
(the space preset's latent_hist run, its settings unchanged) on e = 0 before control step K and the true e from K on,
in training, in its evaluations and in its demonstrations' observations (the oracle itself acts on the true
physics, as in every run). Evaluate it afterwards with `reveal.py OUT --steps K 0 99`: success at K is what a
perfect estimator from step K would get with a policy that was trained to expect it.

    python benchmarks/scripts/probes/late_reveal.py OUT --reveal-step 16 [--seed 0] [--threads 1]
    python benchmarks/scripts/probes/late_reveal.py OUT --reveal-step 16 --phase2            (RMA's phase 2)
    python benchmarks/scripts/probes/late_reveal.py OUT --reveal-step 16 --evaluate DIR      (on its estimate)

Phase 2 and the evaluation keep the reveal: the module's estimate (and, in DAgger's first iteration, the true e)
reaches the policy from step K on, e = 0 before it, as the policy was trained; the module itself is unchanged.

Resumable (run it again with the same arguments). The environments step in this process (a wrapper around the
task does not reach the forkserver workers), which costs little beside the learner's updates.
"""
import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reveal import RevealAt

from adaptgrasp.learning import train as train_module
from adaptgrasp.reproduce import plan


def _estimate_from(step: int) -> None:
    """Every EstimatedContext in this process hands the policy e = 0 before control step `step`."""
    from adaptgrasp.learning.adapt import EstimatedContext

    observe, reset = EstimatedContext._observe, EstimatedContext.reset

    def counted_reset(self, **kwargs):
        self._t = -1
        return reset(self, **kwargs)

    def late_observe(self, obs, info, window):
        self._t += 1
        obs, info = observe(self, obs, info, window)
        if self._t < step:
            obs, info = {**obs, "e": np.zeros_like(obs["e"])}, {**info, "e": np.zeros_like(info["e"])}
        return obs, info

    EstimatedContext.reset, EstimatedContext._observe = counted_reset, late_observe


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("--reveal-step", type=int, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--total-steps", type=int, default=None, help="default: the preset's")
    parser.add_argument("--phase2", action="store_true", help="fit the adaptation module on the trained policy")
    parser.add_argument("--evaluate", metavar="DIR", help="evaluate it on its module's estimate (1,000 episodes)")
    parser.add_argument("--task", default="adaptgrasp/GraspLiftSpace-v0",
                        help="default: v0, the task of the latent_hist run the reveal probe measured")
    args = parser.parse_args()
    if not 0 <= args.reveal_step <= 50:
        raise SystemExit(f"--reveal-step must lie in [0, 50] (the episode's control steps), got {args.reveal_step}")
    _, config = plan("space", variants=["latent_hist"], seeds=[args.seed])["runs"][0]
    config = dataclasses.replace(config, task=dataclasses.replace(config.task, id=args.task))
    if args.total_steps is not None:
        config = dataclasses.replace(config, total_steps=args.total_steps)
    mask = np.ones(len(config.task_config().physics_ranges.names), bool)
    if args.phase2 or args.evaluate:
        _estimate_from(args.reveal_step)
        if args.phase2:
            from adaptgrasp.learning.adapt import MODULE_DIR, adapt

            out = Path(args.out)
            print(json.dumps(adapt(out, resume=(out / MODULE_DIR / "data.npz").exists(), progress=True).get("iterations")))
        if args.evaluate:
            from adaptgrasp.evaluation.evaluate import EvalSpec, evaluate_run

            summary = evaluate_run(args.out, args.evaluate, EvalSpec(episodes=1000, e_mode="estimated"))
            print(json.dumps({k: summary[k] for k in ("episodes", "success_rate", "success_ci95")}))
        return

    def inner(env):
        return RevealAt(env, args.reveal_step, mask)

    base = train_module.make_variant_env

    def make_variant_env(**kwargs):
        return base(**kwargs, inner=inner)

    def make_vec_env(config, seed, n_envs=None, subprocess=True):
        from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

        kwargs = train_module.run_env_kwargs(config)
        envs = DummyVecEnv([lambda: make_variant_env(**kwargs) for _ in range(n_envs or config.n_envs)])
        envs.seed(seed)
        return VecMonitor(envs)

    train_module.make_variant_env = make_variant_env  # evaluation and demonstrations
    train_module.make_vec_env = make_vec_env
    out = Path(args.out)
    summary = train_module.train(out, config, resume=(out / "config.json").exists(), progress=True,
                                 threads=args.threads)
    (out / "late_reveal.json").write_text(json.dumps({"reveal_step": args.reveal_step, "seed": args.seed}) + "\n")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
