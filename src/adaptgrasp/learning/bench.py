"""Learning benchmarks: `adaptgrasp bench observability` and `adaptgrasp bench sac`.

`bench sac`: milliseconds per SAC update (SB3, batch 256, 256 x 256, the latent_env observation size) with the
default and the fused Adam, on 2 and on 1 torch threads; the learner bounds training speed on a CPU. Also the
visual variant's update, SB3's (separate actor and critic CNNs) against `SnapshotSAC`'s (one CNN), and the latter
with DrQ's random-shift augmentation (TrainConfig.visual.image_shift), also on episode-grouped batches
(TrainConfig.visual.snapshot_group); on the heap settings training runs with
(learning.heap.keep_freed_memory) and on glibc's defaults, each in a fresh process, with page faults per update.

`bench observability`: can any policy of an observation act like the oracle? Behaviour cloning says.

An MLP is fitted (mean squared error) to the oracle's actions on its noise-free episodes, seen through the
`latent_env` observation with p_t of 3 entries (the displacement) and of 5 (plus finger gap and TCP height), and then
rolled out on held-out seeds. Cloning success far below the oracle's means the observation hides something the
oracle acts on: no reinforcement learner on it can do better than that gap allows either.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from adaptgrasp.learning.heap import keep_freed_memory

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
    from adaptgrasp.sim.config import TaskConfig
    from adaptgrasp.sim.episodes import run_episodes, summarize

    if episodes < 2 or rollouts < 1 or steps < 1:
        raise ValueError("episodes must be >= 2, rollouts and steps >= 1")
    torch.set_num_threads(1)  # a success measurement, not a timing: leave the other core to other work
    result = {"machine": machine(), "oracle_episodes": episodes, "rollouts": rollouts, "fit_steps": steps,
              "variant": "latent_env", "cloning": {}}
    for proprioception in (False, True):
        task = TaskConfig(proprioception=proprioception, setpoint_error=False)
        env = make_variant_env("latent_env", task, str(grammar_dir))
        policy, loss, n = _clone(scripted_transitions(env, episodes, BC_SEED + seed), steps, seed)
        records = run_episodes(env, _Cloned(policy), range(BC_SEED + 100_000, BC_SEED + 100_000 + rollouts))
        env.close()
        summary = summarize(records)
        outcomes = {k: v for k, v in summary["failures"].items()} | {"none": round(summary["success_rate"] * rollouts)}
        result["cloning"][f"d_p={5 if proprioception else 3}"] = {
            "observation_size": int(env.observation_space.shape[0]), "transitions": n, "final_mse": round(loss, 5),
            "success_rate": summary["success_rate"], "outcomes": dict(sorted(outcomes.items()))}
    return result


class _Cloned:
    """A cloned policy (observation -> action) for the episode runner."""

    def __init__(self, act):
        self.act = act

    def start(self, env, obs, info) -> None:
        pass


def _spaces_only_env(observation_space, act_dim: int):
    """The smallest gymnasium env SB3 accepts: SAC updates read the replay buffer, never the env."""
    import gymnasium as gym
    from gymnasium import spaces

    class SpacesOnly(gym.Env):
        action_space = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)

        def __init__(self):
            self.observation_space = observation_space

        def reset(self, seed=None, options=None):
            return self.observation_space.sample(), {}

        def step(self, action):
            return self.observation_space.sample(), 0.0, False, False, {}

    return SpacesOnly()


def _time_updates(model, repeats: int, updates: int) -> dict:
    """Median ms per update over `repeats` calls of `updates` updates each, after a warm-up; with the page faults
    per update and the share of the process's CPU time spent in the kernel over those calls."""
    import resource
    import time

    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))
    model.train(gradient_steps=2, batch_size=256)  # warm-up
    times = []
    before = resource.getrusage(resource.RUSAGE_SELF)
    for _ in range(repeats):
        start = time.perf_counter()
        model.train(gradient_steps=updates, batch_size=256)
        times.append((time.perf_counter() - start) / updates * 1e3)
    after = resource.getrusage(resource.RUSAGE_SELF)
    kernel = after.ru_stime - before.ru_stime
    return {"ms": round(float(np.median(times)), 2),
            "page_faults": round((after.ru_minflt - before.ru_minflt) / (repeats * updates), 1),
            "kernel_share": round(kernel / max(kernel + after.ru_utime - before.ru_utime, 1e-9), 3)}


def sac_updates(repeats: int = 5, updates: int = 80, obs_dim: int = 45, seed: int = 0) -> dict:
    """Median ms per SAC update for each (optimizer, threads) setting, on a full synthetic replay buffer."""
    import torch
    from gymnasium import spaces
    from stable_baselines3 import SAC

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
            space = spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
            model = SAC("MlpPolicy", _spaces_only_env(space, 4), batch_size=256, buffer_size=10_000,
                        learning_starts=0, gamma=0.8, tau=0.01, ent_coef="auto", device="cpu", seed=seed,
                        policy_kwargs={"net_arch": [256, 256], "optimizer_kwargs": optimizer_kwargs})
            buffer = model.replay_buffer
            for _ in range(2_000):
                buffer.add(rng.uniform(-1, 1, (1, obs_dim)), rng.uniform(-1, 1, (1, obs_dim)),
                           rng.uniform(-1, 1, (1, 4)), rng.normal(size=1), np.array([False]), [{}])
            result["ms_per_update"][f"{name}_threads{threads}"] = _time_updates(model, repeats, updates)["ms"]
        # each heap setting in a fresh process: mallopt holds for the rest of a process, and neither arm should
        # inherit the heap another left behind (nor this one, in a test session, the pinned thresholds)
        for key, keep_heap in (("visual", True), ("visual_glibc_default_heap", False)):
            with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
                result[key] = pool.submit(visual_updates, repeats, max(1, updates // 8), seed, keep_heap).result()
    finally:
        torch.set_num_threads(threads_before)
    return result


def split_entropy_model(seed: int = 0, obs_dim: int = 45):
    """The x1 arm's learner (`SplitEntropySAC` with a held target of -3, 256 x 256, batch 256, fused Adam) on a replay
    buffer of 2,000 synthetic transitions, 30 % of them held: what the MLP update benchmarks time."""
    from gymnasium import spaces

    from adaptgrasp.learning.split_entropy import SplitEntropySAC

    rng = np.random.default_rng(seed)
    space = spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
    model = SplitEntropySAC(
        "MlpPolicy", _spaces_only_env(space, 4), batch_size=256, buffer_size=10_000, learning_starts=0, gamma=0.9,
        tau=0.01, ent_coef="auto", device="cpu", seed=seed, held_target_entropy=-3.0,
        policy_kwargs={"net_arch": [256, 256], "optimizer_kwargs": {"fused": True}})
    for _ in range(2_000):
        model.replay_buffer.add(rng.uniform(-1, 1, (1, obs_dim)), rng.uniform(-1, 1, (1, obs_dim)),
                                rng.uniform(-1, 1, (1, 4)), rng.normal(size=1), np.array([False]),
                                [{"is_grasped": bool(rng.random() < 0.3)}])
    return model


def visual_model(learner, policy, seed: int = 0, channels_last: bool = True, **extra):
    """A visual-variant learner (64 x 64 RGB-D snapshot, 256 x 256, batch 256, fused Adam) on a replay buffer of 80
    synthetic episodes of 25 transitions, one snapshot each: what the update benchmarks time. channels_last: the
    CNN's input layout (SnapshotCNN's)."""
    from gymnasium import spaces

    from adaptgrasp.learning.variants import IMAGE_SIZE
    from adaptgrasp.learning.visual import SnapshotCNN, SnapshotReplayBuffer

    space = spaces.Dict({"image": spaces.Box(0, 255, (4, IMAGE_SIZE, IMAGE_SIZE), np.uint8),
                         "p": spaces.Box(-np.inf, np.inf, (5,), np.float32)})
    rng = np.random.default_rng(seed)
    episodes = [rng.integers(0, 256, (1, 4, IMAGE_SIZE, IMAGE_SIZE), dtype=np.uint8) for _ in range(80)]
    model = learner(policy, _spaces_only_env(space, 4), batch_size=256, buffer_size=10_000, learning_starts=0,
                    gamma=0.8, tau=0.01, ent_coef="auto", device="cpu", seed=seed,
                    replay_buffer_class=SnapshotReplayBuffer, **extra,
                    policy_kwargs={"net_arch": [256, 256], "optimizer_kwargs": {"fused": True},
                                   "features_extractor_class": SnapshotCNN,
                                   "features_extractor_kwargs": {"features_dim": 32,
                                                                 "channels_last": channels_last}})
    for i in range(2_000):
        obs = {"image": episodes[i // 25], "p": rng.uniform(-1, 1, (1, 5)).astype(np.float32)}
        nxt = {"image": episodes[i // 25], "p": rng.uniform(-1, 1, (1, 5)).astype(np.float32)}
        model.replay_buffer.add(obs, nxt, rng.uniform(-1, 1, (1, 4)), rng.normal(size=1),
                                np.array([i % 25 == 24]), [{}])
    return model


def visual_updates(repeats: int, updates: int, seed: int = 0, keep_heap: bool = True) -> dict:
    """ms per update of the visual variant (64 x 64 RGB-D snapshot, fused Adam, 2 torch threads): SB3's SAC with its
    separate actor and critic CNNs against `SnapshotSAC` (one CNN, trained by the critic loss), on the same replay
    contents; with page faults per update and the kernel's share of CPU time. keep_heap: `keep_freed_memory` first,
    as visual training does (it holds for the rest of the process: `sac_updates` runs each setting in its own).
    The shifted update also with the CNN's input in the contiguous (NCHW) layout, the layout before SnapshotCNN
    took NHWC, and with batches of 64 episodes x 4 transitions (TrainConfig.snapshot_group 4: each CNN on 64
    snapshots); those three also on 1 torch thread (`ms_per_update_threads1`), as `reproduce` runs side by side."""
    import torch
    from stable_baselines3 import SAC

    from adaptgrasp.learning.variants import IMAGE_SIZE
    from adaptgrasp.learning.visual import SnapshotSAC, SnapshotSACPolicy

    if keep_heap:
        keep_freed_memory()
    result = {"image": [4, IMAGE_SIZE, IMAGE_SIZE], "torch_threads": 2, "updates_per_repeat": updates,
              "heap": "kept (keep_freed_memory)" if keep_heap else "glibc default", "ms_per_update": {},
              "page_faults_per_update": {}, "kernel_share": {}, "ms_per_update_threads1": {}}
    shift4 = {"image_shift": 4}
    arms = (("sb3_sac_separate_cnns", SAC, "MultiInputPolicy", {}),
            ("snapshot_sac_one_cnn", SnapshotSAC, SnapshotSACPolicy, {}),
            ("snapshot_sac_one_cnn_image_shift4", SnapshotSAC, SnapshotSACPolicy, shift4),
            ("snapshot_sac_one_cnn_image_shift4_contiguous", SnapshotSAC, SnapshotSACPolicy,
             {**shift4, "channels_last": False}),
            ("snapshot_sac_one_cnn_image_shift4_group4", SnapshotSAC, SnapshotSACPolicy,
             {**shift4, "snapshot_group": 4}))
    for threads in (2, 1):
        torch.set_num_threads(threads)
        for name, learner, policy, extra in arms if threads == 2 else arms[2:]:
            timing = _time_updates(visual_model(learner, policy, seed, **extra), repeats, updates)
            if threads == 1:
                result["ms_per_update_threads1"][name] = timing["ms"]
                continue
            result["ms_per_update"][name] = timing["ms"]
            result["page_faults_per_update"][name] = timing["page_faults"]
            result["kernel_share"][name] = timing["kernel_share"]
    return result
