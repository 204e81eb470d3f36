"""Adapting without being told e: RMA's phase 2 (Kumar et al. 2021) for the `latent_hist` variant.

Phase 1 is an ordinary training run of `latent_hist`: SAC on [z_0 || p_t || e] with the true e, z_0 from the grammar
encoder whose fusion never saw e. Phase 2 (`adapt`) freezes that policy and fits an adaptation module phi that
estimates e from the last HISTORY control steps of what the robot senses and does:

    e_hat_t = phi(x_{t-H+1} .. x_t),   x_s = [p_s || wrist wrench and jaw forces_s / FORCE_UNIT || a_{s-1} || 1]

(p_s the variant's execution state; the force readings of `TaskConfig.force_sensing`; a_{s-1} the action that led to
step s, zero at the reset; the last entry marks a real step, so the zero padding before the episode's first step is
told apart). e_hat_t uses steps <= t only. The module regresses e itself (the policy reads e raw, scaled by
`TrainConfig.input_e_scale`), on rollouts of the frozen policy acting on the module's own estimates (DAgger: the
first iteration's rollouts act on the true e, the expert; each later one on the estimates of the module fit so far;
the data of every iteration is kept).

Deployment and evaluation: `EstimatedContext` (an inner wrapper of the variant's environment) puts e_hat_t where the
observation has e; `adaptgrasp eval RUN --e-mode estimated` uses it.
"""

from __future__ import annotations

import io
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from adaptgrasp.files import write_atomic, write_json

HISTORY = 20
"""Control steps the module reads (1 s at 20 Hz; RMA used 50 steps at 100 Hz, HORA 30 at 20 Hz). The space task's
episode is 30 steps; its lift starts at about step 15, after which the load tells the mass."""
FORCE_UNIT = 10.0
"""The force readings (N, N m) enter in tens: order 1, like p_t."""
ADAPT_SEED = 3_000_000
"""Phase-2 rollouts use seeds ADAPT_SEED + i, its validation ADAPT_SEED + 900,000 + i: disjoint from training
(seed * 1000 + step), evaluation and the oracle episodes (2,000,000 + ...)."""
VALIDATION_OFFSET = 900_000
MODULE_DIR = "adaptation"
"""The module's folder inside the phase-1 run folder."""


def step_features(obs: dict, previous_action: np.ndarray) -> np.ndarray:
    """x_s of the module docstring (float32), from the task's raw observation dict."""
    from adaptgrasp.learning.variants import execution_state

    if "force" not in obs:
        raise ValueError("the adaptation module reads the force readings: the task needs force_sensing=True")
    return np.concatenate([execution_state(obs), np.asarray(obs["force"], np.float32) / FORCE_UNIT,
                           np.asarray(previous_action, np.float32), [1.0]]).astype(np.float32)


class History:
    """The last `length` step features, oldest first, zero-padded before the episode's first step."""

    def __init__(self, step_size: int, length: int = HISTORY):
        self.window = np.zeros((length, step_size), np.float32)

    def clear(self) -> None:
        self.window[:] = 0.0

    def push(self, features: np.ndarray) -> np.ndarray:
        """Append one step; returns the flattened window (a copy) the estimate at this step reads."""
        self.window[:-1] = self.window[1:]
        self.window[-1] = features
        return self.window.reshape(-1).copy()


@dataclass(frozen=True)
class ModuleConfig:
    step_size: int
    d_e: int
    history: int = HISTORY
    width: int = 256


def build_module(config: ModuleConfig):
    """phi: an MLP over the flattened window, tanh onto e's [-1, 1]."""
    from torch import nn

    return nn.Sequential(nn.Linear(config.history * config.step_size, config.width), nn.ReLU(),
                         nn.Linear(config.width, config.width), nn.ReLU(),
                         nn.Linear(config.width, config.d_e), nn.Tanh())


class AdaptationModule:
    """phi with its configuration; `estimate` maps one flattened window to e_hat (numpy)."""

    def __init__(self, config: ModuleConfig, net=None):
        import torch

        self.config = config
        self.net = net if net is not None else build_module(config)
        self.net.eval()
        self._torch = torch

    def estimate(self, window: np.ndarray) -> np.ndarray:
        with self._torch.inference_mode():
            x = self._torch.as_tensor(window, dtype=self._torch.float32).reshape(1, -1)
            return self.net(x)[0].numpy().astype(np.float32)

    def save(self, folder) -> None:
        """module.pt and module.json, each written atomically."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        buffer = io.BytesIO()
        self._torch.save(self.net.state_dict(), buffer)
        write_atomic(folder / "module.pt", buffer.getvalue())
        write_json(folder / "module.json", asdict(self.config))

    @classmethod
    def load(cls, folder) -> AdaptationModule:
        import torch

        folder = Path(folder)
        if not (folder / "module.pt").exists():
            raise ValueError(f"no adaptation module in {folder}: run `adaptgrasp adapt RUN` on a finished "
                             "latent_hist run first")
        config = ModuleConfig(**json.loads((folder / "module.json").read_text()))
        module = cls(config)
        module.net.load_state_dict(torch.load(folder / "module.pt", weights_only=True))
        module.net.eval()
        return module


class HistoryWindow(gym.Wrapper):
    """Adds obs["history"]: the flattened window of the last `history` steps' x_s (the module docstring), which the
    estimate at this step, or a policy that reads its history end to end (`latent_window`), may use."""

    def __init__(self, env, history: int = HISTORY):
        super().__init__(env)
        self.history = History(step_size(env), history)
        self.observation_space = gym.spaces.Dict({
            **env.observation_space.spaces,
            "history": gym.spaces.Box(-np.inf, np.inf, (history * step_size(env),), dtype=np.float32)})

    def _observe(self, obs: dict, info: dict, window: np.ndarray) -> tuple[dict, dict]:
        return {**obs, "history": window}, info

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.history.clear()
        window = self.history.push(step_features(obs, np.zeros(self.action_space.shape, np.float32)))
        return self._observe(obs, info, window)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        window = self.history.push(step_features(obs, np.clip(action, -1.0, 1.0)))
        obs, info = self._observe(obs, info, window)
        return obs, reward, terminated, truncated, info


class EstimatedContext(HistoryWindow):
    """Puts the module's e_hat_t where the task's observation (and its reset info) has e; the true e stays in
    info["e_true"], the estimate in info["e_estimate"]. act_on_true keeps the true e in the observation (DAgger's
    expert rollouts) while still estimating. Every step's (window, true e) is appended to `collected` when
    `record` is set."""

    def __init__(self, env, module: AdaptationModule | None, act_on_true: bool = False, record: bool = False,
                 history: int = HISTORY):
        super().__init__(env, history)
        self.observation_space = env.observation_space  # e replaced, no window added
        self.module, self.act_on_true, self.record = module, act_on_true, record
        self.collected: list[tuple[np.ndarray, np.ndarray]] = []

    def _observe(self, obs: dict, info: dict, window: np.ndarray) -> tuple[dict, dict]:
        true = np.asarray(info.get("e_true", info["e"]), np.float32)
        estimate = self.module.estimate(window) if self.module is not None else np.zeros_like(true)
        if self.record:
            self.collected.append((window, true.copy()))
        seen = true if self.act_on_true else estimate
        info = {**info, "e_true": true, "e_estimate": estimate, "e": seen.copy()}
        return {**obs, "e": seen.copy()}, info


def step_size(env) -> int:
    """x_s's length for a task environment (unwrapped or not)."""
    base = env.unwrapped
    proprio = base.observation_space.spaces.get("proprio")
    return 3 + (proprio.shape[0] if proprio is not None else 0) + 8 + base.action_space.shape[0] + 1


@dataclass(frozen=True)
class AdaptConfig:
    iterations: int = 4
    """DAgger iterations: the first rolls out on the true e, each later one on the current module's estimates."""
    # Fewer episodes with more epochs memorized the episodes (docs/adaptation.md, "The first fit").
    episodes: int = 1000
    """Rollout episodes per iteration."""
    epochs: int = 10
    """Passes over the aggregated data after each iteration."""
    validation_episodes: int = 200
    """Episodes (acting on the estimates) that measure the estimate's error per step and the success."""
    batch_size: int = 256
    learning_rate: float = 1e-3
    seed: int = 0

    def __post_init__(self):
        from adaptgrasp.checks import require_ints

        require_ints("adapt", self, {"iterations": 1, "episodes": 1, "epochs": 1, "validation_episodes": 1,
                                     "batch_size": 1, "seed": 0})
        if not 0 < self.learning_rate <= 1:
            raise ValueError(f"adapt.learning_rate must lie in (0, 1], got {self.learning_rate}")


def _rollouts(env, wrapper: EstimatedContext, policy, seeds) -> tuple[list[dict], list]:
    from adaptgrasp.sim.episodes import ModelPolicy, run_episode

    agent = ModelPolicy(policy)
    records, episodes = [], []
    for seed in seeds:
        wrapper.collected = []
        records.append(run_episode(env, agent, seed)[0])
        episodes.append(wrapper.collected)
    return records, episodes


def _fit(module: AdaptationModule, x: np.ndarray, y: np.ndarray, config: AdaptConfig, rng) -> float:
    """Epochs of MSE regression of e on the windows; returns the last epoch's mean loss."""
    import torch

    net = module.net
    net.train()
    optimizer = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
    xt, yt = torch.as_tensor(x), torch.as_tensor(y)
    loss_mean = float("nan")
    for _ in range(config.epochs):
        order = rng.permutation(len(x))
        losses = []
        for start in range(0, len(x), config.batch_size):
            idx = torch.as_tensor(order[start:start + config.batch_size])
            loss = torch.nn.functional.mse_loss(net(xt[idx]), yt[idx])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(float(loss.detach()))
        loss_mean = float(np.mean(losses))
    net.eval()
    return loss_mean


def error_by_step(episodes: list, horizon: int, names: list[str]) -> dict:
    """Mean |e_hat - e| per entry of e at each step of the episode (over the episodes that reached it)."""
    sums, counts = np.zeros((horizon + 1, len(names))), np.zeros(horizon + 1)
    for steps in episodes:
        for t, (estimate, true) in enumerate(steps):
            sums[t] += np.abs(estimate - true)
            counts[t] += 1
    reached = counts > 0
    mean = sums[reached] / counts[reached, None]
    return {"step": np.flatnonzero(reached).tolist(), "episodes": counts[reached].astype(int).tolist(),
            **{name: np.round(mean[:, i], 4).tolist() for i, name in enumerate(names)}}


def adapt(run_dir, config: AdaptConfig = AdaptConfig(), resume: bool = False, progress: bool = True) -> dict:
    """Phase 2 on a latent_hist run folder: RUN/adaptation/{module.pt, module.json, adapt.json,
    estimate_error.png}. The aggregated data and the module are saved after every iteration, so an interrupted
    phase 2 resumes with resume=True; a finished one is never overwritten."""
    import torch
    from tqdm import tqdm

    from adaptgrasp.learning.runs import load_policy, read_config
    from adaptgrasp.learning.variants import make_variant_env, run_env_kwargs
    from adaptgrasp.sim.episodes import ModelPolicy, run_episode

    run = Path(run_dir)
    train_config = read_config(run)
    if train_config.variant != "latent_hist":
        raise ValueError(f"{run} is a {train_config.variant} run: phase 2 needs a latent_hist run (train one with "
                         "`adaptgrasp train --variant latent_hist ...`)")
    folder = run / MODULE_DIR
    if (folder / "adapt.json").exists():
        raise ValueError(f"{folder} already holds a finished adaptation module; move it aside to fit another")
    state_path = folder / "data.npz"
    if state_path.exists() and not resume:
        raise ValueError(f"{folder} holds an interrupted phase 2; pass --resume to continue it, or move it aside")
    torch.set_num_threads(1)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    policy = load_policy(run)
    holder = {}

    def inner(env):
        holder["wrapper"] = EstimatedContext(env, None, record=True)
        return holder["wrapper"]

    env = make_variant_env(**run_env_kwargs(train_config), inner=inner)
    wrapper: EstimatedContext = holder["wrapper"]
    names = list(env.unwrapped.context_names)
    module = AdaptationModule(ModuleConfig(step_size=step_size(env), d_e=len(names)))
    xs, ys, history, start = [], [], [], 0
    if state_path.exists():
        saved = np.load(state_path)
        xs, ys, start = [saved["x"]], [saved["y"]], int(saved["iterations_done"])
        module = AdaptationModule.load(folder)
        history = json.loads((folder / "iterations.json").read_text())
    bar = tqdm(total=config.iterations * config.episodes + config.validation_episodes, disable=not progress,
               desc="adaptation (phase 2)", unit="ep", initial=start * config.episodes)
    try:
        for iteration in range(start, config.iterations):
            wrapper.module, wrapper.act_on_true = module, iteration == 0
            first = ADAPT_SEED + config.seed * 100_000 + iteration * config.episodes
            records, episodes = _rollouts(env, wrapper, policy, range(first, first + config.episodes))
            bar.update(config.episodes)
            xs.append(np.stack([w for steps in episodes for w, _ in steps]))
            ys.append(np.stack([e for steps in episodes for _, e in steps]))
            loss = _fit(module, np.concatenate(xs), np.concatenate(ys), config, rng)
            history.append({"iteration": iteration, "acted_on": "true e" if iteration == 0 else "estimate",
                            "rollout_success": round(float(np.mean([r["success"] for r in records])), 4),
                            "samples": int(sum(len(x) for x in xs)), "train_mse": round(loss, 5)})
            module.save(folder)
            write_json(folder / "iterations.json", history)
            buffer = io.BytesIO()
            np.savez(buffer, x=np.concatenate(xs), y=np.concatenate(ys), iterations_done=iteration + 1)
            write_atomic(state_path, buffer.getvalue())
        wrapper.module, wrapper.act_on_true, wrapper.record = module, False, False
        seeds = range(ADAPT_SEED + VALIDATION_OFFSET, ADAPT_SEED + VALIDATION_OFFSET + config.validation_episodes)
        errors, successes = [], []
        agent = ModelPolicy(policy)
        for seed in seeds:
            steps = []

            def keep(obs, action, next_obs, reward, terminated, truncated, info, steps=steps):
                steps.append((info["e_estimate"], info["e_true"]))

            record, first_info = run_episode(env, agent, seed, None, keep)
            steps.insert(0, (first_info["e_estimate"], first_info["e_true"]))
            errors.append(steps)
            successes.append(float(record["success"]))
            bar.update()
    finally:
        bar.close()
        env.close()
    curve = error_by_step(errors, env.unwrapped.config.horizon, names)
    result = {"run": str(run), "config": asdict(config), "history": HISTORY, "iterations": history,
              "validation": {"episodes": config.validation_episodes, "success_on_estimate": float(np.mean(successes)),
                             "error_by_step": curve, "final_error": {n: curve[n][-1] for n in names}}}
    error_figure(curve, names, folder / "estimate_error.png")
    write_json(folder / "adapt.json", result)
    state_path.unlink()
    return result


def error_figure(curve: dict, names: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name in names:
        ax.plot(curve["step"], curve[name], label=name)
    ax.set_xlabel("control step within the episode")
    ax.set_ylabel("mean |e_hat - e| (normalized units)")
    ax.set_title("adaptation module: which entries of e become known, and when")
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
