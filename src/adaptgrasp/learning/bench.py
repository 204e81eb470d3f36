"""Learning benchmarks: `adaptgrasp bench observability` and `adaptgrasp bench sac`.

`bench sac`: milliseconds per SAC update (SB3, batch 256, 256 x 256, the latent_env observation size) with the
default and the fused Adam, on 2 and on 1 torch threads; the learner bounds training speed on a CPU.

`bench observability`: can any policy of an observation act like the oracle? Behaviour cloning says.

An MLP is fitted (mean squared error) to the oracle's actions on its noise-free episodes, seen through the
`latent_env` observation with p_t of 3 entries (the displacement) and of 5 (plus finger gap and TCP height), and then
rolled out on held-out seeds. Cloning success far below the oracle's means the observation hides something the
oracle acts on: no reinforcement learner on it can do better than that gap allows either.
"""

from __future__ import annotations

import numpy as np

BC_SEED = 3_000_000
"""Oracle episodes use seeds BC_SEED + i, the rollouts BC_SEED + 100,000 + i."""


def _clone(transitions: list[dict], steps: int, seed: int):
    import torch

    torch.manual_seed(seed)
    ends = np.cumsum([0] + [t["terminated"] or t["truncated"] for t in transitions[:-1]])
    clean = ends % 2 == 0  # scripted_transitions adds noise to every other episode: clone the clean ones
    x = torch.tensor(np.stack([t["obs"] for t in transitions])[clean])
    y = torch.tensor(np.stack([t["action"] for t in transitions])[clean])
    mean, std = x.mean(0), x.std(0) + 1e-6
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                              torch.nn.ReLU(), torch.nn.Linear(256, y.shape[1]), torch.nn.Tanh())
    optimizer = torch.optim.Adam(net.parameters(), 1e-3)
    for _ in range(steps):
        batch = torch.randint(0, len(x), (256,))
        loss = ((net((x[batch] - mean) / std) - y[batch]) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return lambda obs: net((torch.as_tensor(obs)[None] - mean) / std)[0].detach().numpy(), loss.item(), int(clean.sum())


def run(grammar_dir, episodes: int = 400, rollouts: int = 60, steps: int = 3000, seed: int = 0) -> dict:
    import torch

    from adaptgrasp.learning.demos import scripted_transitions
    from adaptgrasp.learning.variants import make_variant_env
    from adaptgrasp.sim.bench import machine
    from adaptgrasp.sim.task import TaskConfig

    if episodes < 2 or rollouts < 1 or steps < 1:
        raise ValueError("episodes must be >= 2, rollouts and steps >= 1")
    torch.set_num_threads(1)  # a success measurement, not a timing: leave the other core to other work
    result = {"machine": machine(), "oracle_episodes": episodes, "rollouts": rollouts, "fit_steps": steps,
              "variant": "latent_env", "cloning": {}}
    for proprioception in (False, True):
        env = make_variant_env("latent_env", TaskConfig(proprioception=proprioception), str(grammar_dir))
        policy, loss, n = _clone(scripted_transitions(env, episodes, BC_SEED + seed), steps, seed)
        successes, failures = 0, {}
        for i in range(rollouts):
            obs, _ = env.reset(seed=BC_SEED + 100_000 + i)
            done = False
            while not done:
                obs, _, terminated, truncated, info = env.step(policy(obs))
                done = terminated or truncated
            successes += bool(info["success"])
            failure = info["failure"] or "none"
            failures[failure] = failures.get(failure, 0) + 1
        env.close()
        result["cloning"][f"d_p={5 if proprioception else 3}"] = {
            "observation_size": int(env.observation_space.shape[0]), "transitions": n, "final_mse": round(loss, 5),
            "success_rate": successes / rollouts, "outcomes": dict(sorted(failures.items()))}
    return result


def _spaces_only_env(obs_dim: int, act_dim: int):
    """The smallest gymnasium env SB3 accepts: SAC updates read the replay buffer, never the env."""
    import gymnasium as gym
    from gymnasium import spaces

    class SpacesOnly(gym.Env):
        observation_space = spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
        action_space = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)

        def reset(self, seed=None, options=None):
            return np.zeros(obs_dim, np.float32), {}

        def step(self, action):
            return np.zeros(obs_dim, np.float32), 0.0, False, False, {}

    return SpacesOnly()


def sac_updates(repeats: int = 5, updates: int = 80, obs_dim: int = 45, seed: int = 0) -> dict:
    """Median ms per SAC update for each (optimizer, threads) setting, on a full synthetic replay buffer."""
    import time

    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.logger import configure

    from adaptgrasp.sim.bench import machine

    if repeats < 1 or updates < 1:
        raise ValueError("repeats and updates must be >= 1")
    rng = np.random.default_rng(seed)
    result = {"machine": machine(), "batch_size": 256, "net_arch": [256, 256], "obs_dim": obs_dim, "act_dim": 4,
              "updates_per_repeat": updates, "repeats": repeats, "ms_per_update": {}}
    threads_before = torch.get_num_threads()
    try:
        for name, optimizer_kwargs, threads in (("adam", {}, 2), ("fused_adam", {"fused": True}, 2),
                                                ("fused_adam", {"fused": True}, 1)):
            torch.set_num_threads(threads)
            model = SAC("MlpPolicy", _spaces_only_env(obs_dim, 4), batch_size=256, buffer_size=10_000,
                        learning_starts=0, gamma=0.8, tau=0.01, ent_coef="auto", device="cpu", seed=seed,
                        policy_kwargs={"net_arch": [256, 256], "optimizer_kwargs": optimizer_kwargs})
            model.set_logger(configure(None, []))
            buffer = model.replay_buffer
            for _ in range(2_000):
                buffer.add(rng.uniform(-1, 1, (1, obs_dim)), rng.uniform(-1, 1, (1, obs_dim)),
                           rng.uniform(-1, 1, (1, 4)), rng.normal(size=1), np.array([False]), [{}])
            model.train(gradient_steps=10, batch_size=256)  # warm-up
            times = []
            for _ in range(repeats):
                start = time.perf_counter()
                model.train(gradient_steps=updates, batch_size=256)
                times.append((time.perf_counter() - start) / updates * 1e3)
            result["ms_per_update"][f"{name}_threads{threads}"] = round(float(np.median(times)), 2)
    finally:
        torch.set_num_threads(threads_before)
    return result
