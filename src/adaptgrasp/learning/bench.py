"""`adaptgrasp bench observability`: can any policy of an observation act like the oracle? Behaviour cloning says.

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
