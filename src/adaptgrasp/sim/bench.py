"""`adaptgrasp bench env`: throughput and latency of the benchmark on this machine (medians, JSON)."""

from __future__ import annotations

import os
import platform
import time

import gymnasium as gym
import mujoco
import numpy as np

from adaptgrasp.sim.episodes import run_episode
from adaptgrasp.sim.scripted import Oracle, ScriptedController
from adaptgrasp.sim.task import GraspLiftEnv


def cpu_description(cpuinfo: str) -> dict:
    """Name, model number and widest vector unit of the first processor in a /proc/cpuinfo text."""
    fields = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            if fields:
                break  # the first processor's block is enough
            continue
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    flags = set(fields.get("flags", "").split())
    return {"cpu": fields.get("model name", ""),
            "cpu_model": ", ".join(f"{k} {fields[k]}" for k in ("cpu family", "model", "stepping") if k in fields),
            "cpu_vector": next((v for v in ("amx_tile", "avx512f", "avx2", "avx") if v in flags), None)}


def machine() -> dict:
    """The machine a figure was measured on. The CPU's model number and widest vector unit go with its name: hosts
    sold under one name ("Intel Xeon Processor @ 2.00GHz") can differ severalfold in SAC update cost."""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = cpu_description(f.read())
    except OSError:
        cpu = {"cpu": platform.processor() or "", "cpu_model": "", "cpu_vector": None}
    return {**cpu, "cores": os.cpu_count(), "python": platform.python_version(), "mujoco": mujoco.__version__,
            "platform": platform.platform()}


def _random_steps(env: GraspLiftEnv, steps: int, seed: int) -> tuple[float, float]:
    """(steps/s counting only step(), steps/s counting resets too) under uniform random actions."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    in_step = 0.0
    start = time.perf_counter()
    for _ in range(steps):
        action = rng.uniform(-1, 1, env.action_space.shape)
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        in_step += time.perf_counter() - t0
        if terminated or truncated:
            env.reset()
    return steps / in_step, steps / (time.perf_counter() - start)


class _TimedSteps(gym.Wrapper):
    """Counts the steps and the seconds spent inside step()."""

    def __init__(self, env):
        super().__init__(env)
        self.steps, self.seconds = 0, 0.0

    def step(self, action):
        t0 = time.perf_counter()
        result = self.env.step(action)
        self.seconds += time.perf_counter() - t0
        self.steps += 1
        return result


def _scripted_steps(env: GraspLiftEnv, episodes: int, seed: int) -> float:
    """Steps/s inside step() under the adaptive oracle (run through the shared episode runner)."""
    timed = _TimedSteps(env)
    oracle = Oracle(ScriptedController("adaptive"))
    for i in range(episodes):
        run_episode(timed, oracle, seed + i)
    return timed.steps / timed.seconds


def _make_env():
    return gym.make("adaptgrasp:adaptgrasp/GraspLift-v0", snapshot=False)


class _NoOpEnv(gym.Env):
    """The task's spaces with no simulation: what the worker pipes alone allow (the IPC ceiling)."""

    def __init__(self):
        task = GraspLiftEnv(snapshot=False)
        self.observation_space, self.action_space = task.observation_space, task.action_space
        self._obs = self.observation_space.sample()

    def reset(self, *, seed=None, options=None):
        return self._obs, {}

    def step(self, action):
        return self._obs, 0.0, False, False, {}


def _ipc_ceiling(steps: int) -> float:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    envs = SubprocVecEnv([_NoOpEnv, _NoOpEnv], start_method="forkserver")
    envs.reset()
    action = np.zeros((2, 4))
    envs.step(action)
    start = time.perf_counter()
    for _ in range(steps // 2):
        envs.step(action)
    rate = 2 * (steps // 2) / (time.perf_counter() - start)
    envs.close()
    return rate


BATCHED_ENVS_PER_WORKER = 8


def _vec_steps(steps: int, seed: int, kind: str) -> float:
    """Total env steps/s of 2 worker processes (random actions): adaptgrasp's BatchedSubprocVecEnv (8 envs per
    worker), SB3 SubprocVecEnv or gymnasium's AsyncVectorEnv (1 env per worker)."""
    rng = np.random.default_rng(seed)
    if kind == "batched":
        from adaptgrasp.sim.vector import BatchedSubprocVecEnv

        envs = BatchedSubprocVecEnv(2, BATCHED_ENVS_PER_WORKER, snapshot=False)
        envs.seed(seed)
        envs.reset()
        n = envs.num_envs
        actions = rng.uniform(-1, 1, (steps // n + 1, n, 4))
        envs.step(actions[0])
        start = time.perf_counter()
        for action in actions[1:]:
            envs.step(action)
        rate = (len(actions) - 1) * n / (time.perf_counter() - start)
        envs.close()
        return rate
    if kind == "sb3":
        from stable_baselines3.common.vec_env import SubprocVecEnv

        envs = SubprocVecEnv([_make_env, _make_env], start_method="forkserver")
        envs.seed(seed)
        envs.reset()
    else:
        envs = gym.make_vec("adaptgrasp/GraspLift-v0", num_envs=2, vectorization_mode="async", snapshot=False)
        envs.reset(seed=seed)
    actions = rng.uniform(-1, 1, (steps // 2 + 1, 2, 4))
    envs.step(actions[0])  # workers warm
    start = time.perf_counter()
    for action in actions[1:]:
        envs.step(action)
    rate = 2 * (steps // 2) / (time.perf_counter() - start)
    envs.close()
    return rate


def run(steps: int = 5000, resets: int = 200, repeats: int = 3, seed: int = 0, progress: bool = True) -> dict:
    from tqdm import tqdm

    if steps < 100 or resets < 10 or repeats < 1:
        raise ValueError("bench needs steps >= 100, resets >= 10, repeats >= 1")
    bar = tqdm(total=repeats * 5 + 1, disable=not progress, desc="bench env")
    env = GraspLiftEnv(snapshot=False)
    step_rates, with_resets, scripted, vec, vec_sb3, vec_gym = [], [], [], [], [], []
    for r in range(repeats):
        a, b = _random_steps(env, steps, seed + r)
        step_rates.append(a)
        with_resets.append(b)
        bar.update()
        scripted.append(_scripted_steps(env, max(10, steps // 30), seed + 1000 * r))
        bar.update()
        vec.append(_vec_steps(steps, seed + r, "batched"))
        bar.update()
        vec_sb3.append(_vec_steps(steps, seed + r, "sb3"))
        bar.update()
        vec_gym.append(_vec_steps(steps, seed + r, "gymnasium"))
        bar.update()
    ipc_ceiling = _ipc_ceiling(steps)
    reset_ms = []
    for i in range(resets):
        t0 = time.perf_counter()
        env.reset(seed=seed + i)
        reset_ms.append(1e3 * (time.perf_counter() - t0))
    env.close()

    # Snapshot cost: time the render inside reset, at the default 128 x 128.
    snap_env = GraspLiftEnv()
    snapshot_ms = []
    original = snap_env._render_snapshot

    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        out = original(*args, **kwargs)
        snapshot_ms.append(1e3 * (time.perf_counter() - t0))
        return out

    snap_env._render_snapshot = timed
    for i in range(resets // 4 + 3):
        snap_env.reset(seed=seed + i)
    snap_env.close()
    bar.update()
    bar.close()
    return {
        "env_steps_per_s": float(np.median(step_rates)),
        "env_steps_per_s_with_resets": float(np.median(with_resets)),
        "scripted_env_steps_per_s": float(np.median(scripted)),
        "vec_env_steps_per_s": float(np.median(vec)),
        "vec_env_steps_per_s_sb3_subproc": float(np.median(vec_sb3)),
        "vec_env_steps_per_s_gymnasium_async": float(np.median(vec_gym)),
        "vec_ipc_ceiling_steps_per_s": float(ipc_ceiling),
        "reset_ms": float(np.median(reset_ms)),
        "snapshot_ms": float(np.median(snapshot_ms[3:])),  # the first renders compile shaders
        "snapshot_resolution": [128, 128],
        "settings": {"steps": steps, "resets": resets, "repeats": repeats, "seed": seed,
                     "actions": "uniform random; scripted = adaptive oracle",
                     "vec": "2 worker processes: adaptgrasp BatchedSubprocVecEnv "
                            f"({BATCHED_ENVS_PER_WORKER} envs each); "
                            "also 1 env each in SB3 SubprocVecEnv (forkserver) and gymnasium AsyncVectorEnv",
                     "steps_per_s": "time inside step() only; *_with_resets also counts reset()"},
        "machine": machine(),
    }
