"""The one episode loop: a policy on a (possibly wrapped) GraspLift environment from a seeded reset to the episode's
end. Evaluation, training's periodic evaluation, the scripted oracle, the oracle episodes that seed SAC's replay
buffer, the demo and the benches all run their episodes through `run_episode`."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, Protocol


class Policy(Protocol):
    """What `run_episode` drives: `start` after each reset, `act` on every observation."""

    def start(self, env, obs, info) -> None: ...

    def act(self, obs): ...


class ModelPolicy:
    """A trained SB3 model, deterministic by default (the evaluation protocol)."""

    def __init__(self, model, deterministic: bool = True):
        self.model, self.deterministic = model, deterministic

    def start(self, env, obs, info) -> None:
        pass

    def act(self, obs):
        return self.model.predict(obs, deterministic=self.deterministic)[0]


StepHook = Callable[[Any, Any, Any, float, bool, bool, dict], None]
"""on_step(obs, action, next_obs, reward, terminated, truncated, info), called after every step."""


def run_episode(env, policy: Policy, seed: int, options: dict | None = None,
                on_step: StepHook | None = None) -> tuple[dict, dict]:
    """One episode from env.reset(seed=seed, options=options); returns (record, the reset's info). The record holds
    seed, success, return, length, failure ('none' on success) and what was drawn (object, gripper, physics)."""
    obs, reset_info = env.reset(seed=seed, options=options)
    policy.start(env, obs, reset_info)
    total, length, done, info = 0.0, 0, False, reset_info
    while not done:
        action = policy.act(obs)
        next_obs, reward, terminated, truncated, info = env.step(action)
        if on_step is not None:
            on_step(obs, action, next_obs, reward, terminated, truncated, info)
        total += float(reward)
        length += 1
        done = terminated or truncated
        obs = next_obs
    record = {"seed": seed, "success": bool(info["success"]), "return": round(total, 4), "length": length,
              "failure": info["failure"] or "none", "object_id": reset_info["object_id"],
              "gripper_id": int(reset_info["gripper_id"]), "physics": reset_info["physics"]}
    return record, reset_info


def run_episodes(env, policy: Policy, seeds: Iterable[int], options: dict | None = None, progress: bool = False,
                 desc: str = "episodes") -> list[dict]:
    """run_episode for each seed (same options for all); one record each, with a progress bar on request."""
    from tqdm import tqdm

    seeds = list(seeds)
    return [run_episode(env, policy, seed, options)[0]
            for seed in tqdm(seeds, disable=not progress, desc=desc, unit="ep")]


def summarize(records: list[dict]) -> dict:
    """Success rate, failure counts, mean return and length of a list of records."""
    n = len(records)
    if not n:
        raise ValueError("summarize needs at least one episode record")
    failures: dict[str, int] = {}
    for r in records:
        if not r["success"]:
            failures[r["failure"]] = failures.get(r["failure"], 0) + 1
    return {"episodes": n, "success_rate": sum(r["success"] for r in records) / n,
            "failures": dict(sorted(failures.items())),
            "mean_return": sum(r["return"] for r in records) / n, "mean_length": sum(r["length"] for r in records) / n}
