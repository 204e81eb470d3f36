"""Several GraspLift environments per worker process, behind Stable-Baselines3's VecEnv interface.

One environment per process (SB3 `SubprocVecEnv`, gymnasium `AsyncVectorEnv`) pays a pipe round trip per step and,
in lock-step, lets every ~5 ms reset (a model is compiled per episode) stall all workers. Stepping a block of
environments per worker amortizes both; on the 2-core machine this is what lifts two workers from ~1,600 to the
throughput that the physics allows.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv


def _worker(remote, parent_remote, n_envs: int, env_fn, env_kwargs: dict) -> None:
    import torch

    import adaptgrasp  # noqa: F401  (registers the task in a fresh process)
    from adaptgrasp.sim.task import GraspLiftEnv

    torch.set_num_threads(1)  # a frozen encoder in every worker must not fight the learner for the cores
    parent_remote.close()
    envs = [(env_fn or GraspLiftEnv)(**env_kwargs) for _ in range(n_envs)]
    seeds: list[int | None] = [None] * n_envs
    try:
        while True:
            command, payload = remote.recv()
            if command == "step":
                results = []
                for i, (env, action) in enumerate(zip(envs, payload)):
                    obs, reward, terminated, truncated, info = env.step(action)
                    info["TimeLimit.truncated"] = truncated and not terminated
                    if terminated or truncated:  # SB3 convention: report the last observation, return a fresh one
                        info["terminal_observation"] = obs
                        obs, reset_info = env.reset(seed=seeds[i])
                        seeds[i] = None
                        info["reset_info"] = reset_info
                    results.append((obs, reward, terminated or truncated, info))
                remote.send(results)
            elif command == "seed":
                seeds = list(payload)
                remote.send(None)
            elif command == "reset":
                out = [env.reset(seed=seed) for env, seed in zip(envs, seeds)]
                seeds = [None] * n_envs
                remote.send(out)
            elif command == "get_attr":
                remote.send([getattr(env, payload) for env in envs])
            elif command == "set_attr":
                name, value = payload
                remote.send([setattr(env, name, value) for env in envs])
            elif command == "env_method":
                name, args, kwargs = payload
                remote.send([getattr(env, name)(*args, **kwargs) for env in envs])
            elif command == "close":
                break
            else:
                raise ValueError(f"unknown command {command!r}")
    finally:
        for env in envs:
            env.close()
        remote.close()


class BatchedSubprocVecEnv(VecEnv):
    """`n_workers` processes, each stepping `envs_per_worker` GraspLiftEnvs; SB3 VecEnv semantics (auto-reset,
    `terminal_observation` in info). `seed(s)` gives sub-environment i the seed s + i, as SB3 does.

    `env_fn` (an importable, picklable callable, default GraspLiftEnv) builds each environment from `env_kwargs`,
    e.g. an observation-variant wrapper."""

    def __init__(self, n_workers: int = 2, envs_per_worker: int = 4, start_method: str = "forkserver",
                 env_fn=None, **env_kwargs):
        for name, value in (("n_workers", n_workers), ("envs_per_worker", envs_per_worker)):
            if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= 256:
                raise ValueError(f"{name} must be an integer in [1, 256], got {value!r}")
        from adaptgrasp.sim.task import GraspLiftEnv

        probe = (env_fn or GraspLiftEnv)(**env_kwargs)  # validates the configuration here, before any process starts
        observation_space, action_space = probe.observation_space, probe.action_space
        probe.close()
        self.envs_per_worker = envs_per_worker
        context = mp.get_context(start_method)
        self.remotes, self.processes = [], []
        for _ in range(n_workers):
            remote, worker_remote = context.Pipe()
            process = context.Process(target=_worker, args=(worker_remote, remote, envs_per_worker, env_fn, env_kwargs),
                                      daemon=True)
            process.start()
            worker_remote.close()
            self.remotes.append(remote)
            self.processes.append(process)
        self._actions = None
        self.closed = False
        super().__init__(n_workers * envs_per_worker, observation_space, action_space)

    def _stack(self, observations: Sequence) -> dict[str, np.ndarray] | np.ndarray:
        if isinstance(observations[0], dict):
            return {key: np.stack([obs[key] for obs in observations]) for key in observations[0]}
        return np.stack(observations)

    def reset(self):
        for remote in self.remotes:
            remote.send(("reset", None))
        results = [item for remote in self.remotes for item in remote.recv()]
        self.reset_infos = [info for _, info in results]
        self._seeds = [None] * self.num_envs
        return self._stack([obs for obs, _ in results])

    def seed(self, seed: int | None = None):
        seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        k = self.envs_per_worker
        for w, remote in enumerate(self.remotes):
            remote.send(("seed", seeds[w * k:(w + 1) * k]))
        for remote in self.remotes:
            remote.recv()
        return seeds

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        k = self.envs_per_worker
        for w, remote in enumerate(self.remotes):
            remote.send(("step", actions[w * k:(w + 1) * k]))

    def step_wait(self):
        results = [item for remote in self.remotes for item in remote.recv()]
        obs, rewards, dones, infos = zip(*results)
        return self._stack(obs), np.array(rewards, dtype=np.float32), np.array(dones), list(infos)

    def _call(self, command: str, payload, indices):
        for remote in self.remotes:
            remote.send((command, payload))
        values = [item for remote in self.remotes for item in remote.recv()]
        return [values[i] for i in self._get_indices(indices)]

    def get_attr(self, attr_name, indices=None):
        return self._call("get_attr", attr_name, indices)

    def set_attr(self, attr_name, value, indices=None):
        self._call("set_attr", (attr_name, value), indices)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return self._call("env_method", (method_name, method_args, method_kwargs), indices)

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(list(self._get_indices(indices)))

    def close(self):
        if self.closed:
            return
        for remote in self.remotes:
            remote.send(("close", None))
        for process in self.processes:
            process.join(timeout=10)
        self.closed = True
