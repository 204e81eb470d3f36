"""Scripted-oracle episodes seen through an observation variant, for seeding SAC's replay buffer.

The task's e-aware oracle (`adaptgrasp.sim.scripted.controller_for`) acts on privileged state; the policy only
ever sees the variant's observation of those transitions. Every other episode gets Gaussian action noise, so the
buffer also holds near-misses and failures (the critic needs to see what not to do). A run that uses them says so
in its config (`TrainConfig.demo_episodes`) and in the report.
"""

from __future__ import annotations

import numpy as np

NOISE_STD = 0.3
"""Standard deviation of the action noise on the noisy half of the episodes (actions live in [-1, 1])."""


def scripted_transitions(env, episodes: int, seed: int, progress: bool = False) -> list[dict]:
    """Roll out `episodes` oracle episodes (seeds seed, seed + 1, ...) on a variant env; one dict per transition."""
    from tqdm import tqdm

    from adaptgrasp.sim.episodes import run_episode

    rng = np.random.default_rng(seed)
    transitions = []

    def keep(obs, action, next_obs, reward, terminated, truncated, info):
        transitions.append({"obs": obs, "next_obs": next_obs, "action": action, "reward": float(reward),
                            "terminated": bool(terminated), "truncated": bool(truncated and not terminated),
                            "success": bool(info["success"]), "is_grasped": bool(info["is_grasped"])})

    for i in tqdm(range(episodes), disable=not progress, desc="oracle episodes", unit="ep"):
        run_episode(env, _NoisyOracle(rng, NOISE_STD if i % 2 == 1 else 0.0), seed + i, on_step=keep)
    return transitions


class _NoisyOracle:
    """The task's e-aware oracle, its actions (float32) with Gaussian noise of std `noise` (0: none) from `rng`."""

    def __init__(self, rng: np.random.Generator, noise: float):
        self.oracle, self.rng, self.noise = None, rng, noise

    def start(self, env, obs=None, info=None) -> None:
        from adaptgrasp.sim.scripted import Oracle, controller_for

        if self.oracle is None:
            self.oracle = Oracle(controller_for(env.unwrapped.config))
        self.oracle.start(env)

    def act(self, obs) -> np.ndarray:
        action = self.oracle.act(obs).astype(np.float32)
        if self.noise:
            action = np.clip(action + self.rng.normal(0.0, self.noise, action.shape), -1.0, 1.0).astype(np.float32)
        return action


def _stack(items):
    if isinstance(items[0], dict):
        return {k: np.stack([item[k] for item in items]) for k in items[0]}
    return np.stack(items)


def _columns(transitions: list[dict], n: int) -> list[list[dict]]:
    """Whole episodes dealt to n columns (each to the shortest so far), so every column is a chain of complete
    episodes, as an environment's column is: n-step returns read consecutive rows of one column. Shorter columns are
    padded by repeating their last transition, which ends an episode and so stands alone."""
    columns: list[list[dict]] = [[] for _ in range(n)]
    episode: list[dict] = []
    for t in transitions:
        episode.append(t)
        if t["terminated"] or t["truncated"]:
            min(columns, key=len).extend(episode)
            episode = []
    if episode:
        raise ValueError("transitions must end with a finished episode (terminated or truncated)")
    rows = max(len(c) for c in columns)
    return [c + [c[-1]] * (rows - len(c)) if c else [] for c in columns]


def add_to_buffer(buffer, transitions: list[dict]) -> int:
    """Add whole episodes, one column of the buffer each (see _columns); returns the number of rows written.
    Episode boundaries and time-limit truncations are kept (SB3's timeout handling)."""
    if not transitions:
        return 0
    n = buffer.n_envs
    columns = _columns(transitions, n)
    if any(not c for c in columns):  # fewer episodes than columns: repeat whole columns
        full = [c for c in columns if c]
        columns = [c if c else full[i % len(full)] for i, c in enumerate(columns)]
    for row in zip(*columns):
        buffer.add(_stack([t["obs"] for t in row]), _stack([t["next_obs"] for t in row]),
                   np.stack([t["action"] for t in row]), np.array([t["reward"] for t in row], np.float32),
                   np.array([t["terminated"] or t["truncated"] for t in row]),
                   [{"TimeLimit.truncated": t["truncated"], "is_grasped": t["is_grasped"]} for t in row])
    return len(columns[0])
