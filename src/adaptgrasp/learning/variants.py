"""The observation variants of paper Sec. 7.1 as wrappers over GraspLift-v0 (z_0 and the image once per episode, at reset).

- `latent`     (32 + d_p): [z_0 || p_t], z_0 from the frozen grammar encoder whose fusion model never saw e
  (Eq. obs_latent);
- `latent_env` (32 + d_p + d_e, d_e = 8 on GraspLift-v0): [z_0 || p_t || e], z_0 from the encoder trained with e injected (Eq. obs_latent_env);
- `visual`:    {"image": the first RGB-D snapshot, uint8 (4, S, S), "p": p_t} (Eq. obs_visual); the CNN that turns
  the image into v_0 lives in the policy (`adaptgrasp.learning.visual`) and is trained through the RL losses;
- `state`      (30, 33 with the set-point error): the privileged reference, [object - TCP || object orientation (4)
  || object extents (3) || nominal mass || gripper parameters (6) || e || finger gap, TCP height (|| set-point error)
  || object - TCP velocity (3, per control step)], lengths in decimetres like p_t: what the latent code should
  ideally carry (a task with more entries of e adds them);
- `state_blind` (22, 25): the same without e (a perfect state estimate, no context);
- `latent_hist` (32 + d_p + d_e): [z_0 || p_t || e] with `latent`'s z_0 (its fusion never saw e), trained on the true e
  (RMA's phase 1) and deployed with e estimated from the episode's history (`learning.adapt`, phase 2);
- `latent_window` (32 + d_p + 20 x 22 on the space task): [z_0 || p_t || the window of the last 20 steps' sensing and
  actions that latent_hist's module reads], no e: history-conditioned SAC, end to end.

p_t is the only part of every vector that the variant lets change within an episode: the object - TCP displacement
and the task's proprioception (d_p = 8 by default: 40 / 48-D), the finger gap and the TCP height (the "joint
configuration" the paper's p_t may hold) and the arm's tracking error. Without proprioception (d_p = 3, the paper's
example) the observation is aliased: while the fingers close and while a held object rises, the displacement stays
the same, so no policy of it can tell "close" from "lift" (`adaptgrasp bench observability`, behaviour cloning of the
oracle: 2 % success from 3-D p_t, 87 % from 5-D). The displacement is fed on a log scale (symlog, P_SYMLOG_UNIT), so
the last millimetres of a grasp move the networks as much as the approach's decimetres; the rest of p_t is in
decimetres (P_SCALE), of order 1 like z_0 and e.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from adaptgrasp.grammar.voxels import EmptyObservationError
from adaptgrasp.learning.config import VARIANTS
from adaptgrasp.sim.config import TaskConfig
from adaptgrasp.sim.task import GraspLiftEnv

IMAGE_SIZE = 64
"""Side of the snapshot the visual policy sees (the 128 x 128 render, area-downsampled)."""
P_SCALE = 10.0
"""The rest of p_t is fed in decimetres: a few centimetres must move an untrained network's output."""
P_SYMLOG_UNIT = 0.005
"""The object - TCP displacement is fed as sign(p) ln(1 + |p| / this) (m): 1 mm reads 0.18 and 3 mm 0.47 where
decimetres give 0.01 and 0.03, and 30 cm still only 4.1 (DreamerV3's symlog, on a 5 mm unit)."""
DEPTH_RANGE = 1.0
"""Depth (m) mapped to the image's 4th channel as 0..255; the camera sits ~0.6 m from the table centre."""


def _check_variant(variant: str) -> str:
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {list(VARIANTS)}, got {variant!r}")
    return variant


def grammar_artifact(grammar_dir, variant: str) -> Path:
    """The frozen-encoder artifact a latent variant reads: <grammar fit>/artifacts/<variant>."""
    path = Path(grammar_dir) / "artifacts" / variant
    if not (path / "hash.txt").exists():
        raise ValueError(f"no grammar artifact at {path}: run `adaptgrasp grammar fit --out {grammar_dir}` first")
    return path


def execution_state(obs) -> np.ndarray:
    """p_t (float32): [symlog(object - TCP / P_SYMLOG_UNIT) (3) || the task's proprioception in decimetres]."""
    parts = [obs["p"], obs["proprio"]] if "proprio" in obs else [obs["p"]]
    p_t = P_SCALE * np.concatenate(parts)
    p = np.asarray(obs["p"], np.float64) / P_SYMLOG_UNIT
    p_t[:3] = np.sign(p) * np.log1p(np.abs(p))
    return p_t.astype(np.float32)


def _p_size(env: GraspLiftEnv) -> int:
    proprio = env.unwrapped.observation_space.spaces.get("proprio")
    return 3 + (proprio.shape[0] if proprio is not None else 0)


class LatentObservation(gym.Wrapper):
    """[z_0 || p_t] or [z_0 || p_t || e]; z_0 is encoded once at reset from (snapshot, gripper, q0, e)."""

    def __init__(self, env: GraspLiftEnv, encoder, with_env: bool):
        super().__init__(env)
        self.with_history = "history" in env.observation_space.spaces  # latent_window's (learning.adapt.HistoryWindow)
        n_e, d_e = env.observation_space["e"].shape[0], encoder.fusion.config.d_e
        if n_e != d_e:
            raise ValueError(f"the grammar encoder reads a context e of {d_e} entries and this task's has {n_e}: fit "
                             f"the grammar on the task (`adaptgrasp grammar fit --task ...`) and pass its folder")
        self.encoder, self.with_env = encoder.freeze(), with_env
        d = encoder.d_z0 + _p_size(env) + (env.observation_space["e"].shape[0] if with_env else 0)
        d += env.observation_space["history"].shape[0] if self.with_history else 0
        self.observation_space = spaces.Box(-np.inf, np.inf, (d,), dtype=np.float32)
        self._z0 = None

    def _observe(self, obs) -> np.ndarray:
        # e as the task (or a wrapper inside this one: context shift, the adaptation module) gives it at each step
        parts = [self._z0, execution_state(obs)] + ([np.asarray(obs["e"], np.float32)] if self.with_env else [])
        parts += [obs["history"]] if self.with_history else []
        return np.concatenate(parts).astype(np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        try:
            codes = self.encoder.encode_env(self.env.unwrapped, info)
            info["snapshot_empty"] = False
        except EmptyObservationError:  # the target is hidden in the snapshot: encode an empty grid, and say so
            r = self.encoder.grid.resolution
            env = self.env.unwrapped
            codes = self.encoder.encode_voxels(np.zeros((r, r, r), bool), float(env.target.nominal_mass),
                                               env.gripper, info["q0"], info["e"])
            info["snapshot_empty"] = True
        self._z0 = codes["z_0"]
        return self._observe(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._observe(obs), reward, terminated, truncated, info


def snapshot_image(snapshot: dict, size: int = IMAGE_SIZE) -> np.ndarray:
    """RGB-D uint8 (4, size, size) from a reset's info['snapshot']: area-downsampled RGB, depth scaled to
    DEPTH_RANGE (0 where nothing was hit)."""
    rgb = np.asarray(snapshot["rgb"], np.float32)
    depth = np.clip(np.asarray(snapshot["depth"], np.float32) / DEPTH_RANGE, 0.0, 1.0) * 255.0
    image = np.concatenate([rgb, depth[..., None]], axis=-1)
    h, w = image.shape[:2]
    if h % size or w % size:
        raise ValueError(f"snapshot {h}x{w} is not a multiple of image size {size}")
    image = image.reshape(size, h // size, size, w // size, 4).mean(axis=(1, 3))
    return np.ascontiguousarray(np.round(image).astype(np.uint8).transpose(2, 0, 1))


class VisualObservation(gym.Wrapper):
    """{"image": the first snapshot as RGB-D uint8 (4, S, S), constant within the episode, "p": p_t}."""

    def __init__(self, env: GraspLiftEnv, image_size: int = IMAGE_SIZE):
        super().__init__(env)
        if not env.unwrapped.config.snapshot:
            raise ValueError("the visual variant needs TaskConfig.snapshot=True")
        self.image_size = image_size
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0, 255, (4, image_size, image_size), dtype=np.uint8),
            "p": spaces.Box(-np.inf, np.inf, (_p_size(env),), dtype=np.float32),
        })
        self._image = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._image = snapshot_image(info["snapshot"], self.image_size)
        return {"image": self._image, "p": execution_state(obs)}, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return {"image": self._image, "p": execution_state(obs)}, reward, terminated, truncated, info


class StateObservation(gym.Wrapper):
    """The privileged reference vector (see the module docstring), read from the simulator; with_env=False leaves
    e out (`state_blind`: what a perfect state estimate gives a robot that is not told the context)."""

    E_START = 3 + 4 + 3 + 1 + 6
    """Where e's entries start (TrainConfig.e_scale scales them there)."""
    SIZE = E_START + 8 + 2 + 3
    """With GraspLift-v0's 8 entries of e; a task with more adds them, and TaskConfig.setpoint_error 3 more (the
    tracking error, in proprio)."""

    def __init__(self, env: GraspLiftEnv, with_env: bool = True):
        super().__init__(env)
        if not env.unwrapped.config.proprioception:
            raise ValueError("the state variant needs TaskConfig.proprioception=True")
        self.with_env = with_env
        n_e = env.observation_space["e"].shape[0] if with_env else 0
        size = self.SIZE - 8 + n_e + (3 if env.unwrapped.config.setpoint_error else 0)
        self.observation_space = spaces.Box(-np.inf, np.inf, (size,), dtype=np.float32)
        self._static = None
        self._previous_p = None

    def _observe(self, obs) -> np.ndarray:
        env = self.env.unwrapped
        quat = np.array(env.data.xquat[env.handles.target_body])
        quat = quat if quat[0] >= 0 else -quat
        # Decimetres, as the other variants' p_t (execution_state): in metres the displacement, gap and height that
        # decide a grasp are ~10x smaller than every other input, and SAC did not learn from them (0 of the last
        # 100 training episodes at 24k steps, where latent_env had 0.25). The velocity is per control step (of the
        # transformed displacement).
        p_t = execution_state(obs)
        velocity = p_t[:3] - self._previous_p
        self._previous_p = p_t[:3].copy()
        e = obs["e"] if self.with_env else []
        return np.concatenate([p_t[:3], quat, self._static, e, p_t[3:], velocity]).astype(np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        env = self.env.unwrapped
        mass_low, mass_high = 0.04, 0.16
        self._static = np.concatenate([
            10.0 * np.asarray(env.target.extents),  # decimetres: order 1
            [2 * (env.target.nominal_mass - mass_low) / (mass_high - mass_low) - 1],
            info["gripper_params"],
        ])
        self._previous_p = execution_state(obs)[:3]
        return self._observe(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._observe(obs), reward, terminated, truncated, info


_ENCODERS: dict = {}


class ContextShift(gym.Wrapper):
    """Changes the e the policy sees (observation and the reset info the encoder reads); the true e stays in
    info["e_true"]. Mode 'true' passes the task's e at every step (with the episode's noise draw added), so it follows
    a drifting context; 'reset' holds the e of the reset all episode; 'stale', 'zero' and a claim hold their e too."""

    def __init__(self, env, noise: float, mode: str, seed: int, claim: dict[str, float] | None = None):
        super().__init__(env)
        self.noise, self.mode, self.claim = noise, mode, dict(claim or {})
        self.rng = np.random.default_rng(seed)
        self._previous = None
        self._seen = None
        self._offset = None

    def _shifted(self, e: np.ndarray) -> np.ndarray:
        if self.mode == "zero":
            seen = np.zeros_like(e)
        elif self.mode == "stale":
            seen = self._previous if self._previous is not None else e
        elif self.claim:
            from adaptgrasp.sim.physics import normalize

            base = self.env.unwrapped
            seen, _ = normalize(base.params.replace(**self.claim), base.config.normalization_ranges)
        else:
            seen = e
        return np.asarray(seen, np.float32)

    def _seen_now(self, e: np.ndarray) -> np.ndarray:
        seen = e if self.mode == "true" and not self.claim else self._seen
        return np.asarray(np.clip(seen + self._offset, -1.0, 1.0) if self.noise > 0 else seen, np.float32)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        true = np.asarray(info["e"], np.float32)
        self._seen = self._shifted(true)
        self._offset = self.rng.normal(0.0, self.noise, true.shape) if self.noise > 0 else 0.0
        self._previous = true
        seen = self._seen_now(true)
        info["e_true"], info["e"] = true, seen.copy()
        return {**obs, "e": seen}, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        seen = self._seen_now(np.asarray(info["e"], np.float32))
        info["e_true"], info["e"] = info["e"], seen.copy()
        return {**obs, "e": seen}, reward, terminated, truncated, info


def _encoder(path: Path):
    """One frozen encoder per artifact per process (workers build many environments)."""
    from adaptgrasp.grammar.encoder import GrammarEncoder

    key = str(path.resolve())
    if key not in _ENCODERS:
        _ENCODERS[key] = GrammarEncoder.load(path)
    return _ENCODERS[key]


def variant_task_config(variant: str, config: TaskConfig | None = None) -> TaskConfig:
    """The task configuration a variant needs: the state variant always reads proprioception and renders no
    snapshot; the others render the snapshot and keep the config's proprioception (it decides d_p)."""
    config = config or TaskConfig()
    _check_variant(variant)
    if variant in ("state", "state_blind"):
        return config.replace(proprioception=True, snapshot=False)
    if variant in ("latent_hist", "latent_window"):  # their history holds the wrist and jaw forces
        return config.replace(snapshot=True, force_sensing=True)
    return config.replace(snapshot=True)


def run_env_kwargs(config, task: TaskConfig | None = None) -> dict:
    """make_variant_env's arguments for a training run's environments (a TrainConfig): everything that decides what
    its policy observes; `task` replaces the run's task (evaluation's shifted copy of it)."""
    grammar = None if config.encoder_artifact is None else str(Path(config.grammar).resolve())
    return {"variant": config.variant, "task": task or config.task_config(), "grammar_dir": grammar}


def make_variant_env(variant: str, task: TaskConfig | None = None, grammar_dir: str | None = None,
                     image_size: int = IMAGE_SIZE, inner=None) -> gym.Env:
    """One GraspLift environment seen through `variant` (importable and picklable, for worker processes).
    inner: an optional wrapper applied to the task before the variant's (e.g. evaluation's context shift)."""
    env = GraspLiftEnv(variant_task_config(variant, task))
    if inner is not None:
        env = inner(env)
    if variant in ("state", "state_blind"):
        return StateObservation(env, with_env=variant == "state")
    if variant == "visual":
        return VisualObservation(env, image_size)
    if grammar_dir is None:
        raise ValueError(f"variant {variant!r} needs grammar_dir (a finished `adaptgrasp grammar fit` folder)")
    if variant == "latent_window":
        from adaptgrasp.learning.adapt import HistoryWindow

        env = HistoryWindow(env)
    artifact = "latent" if variant in ("latent_hist", "latent_window") else variant  # z_0 that needs no e
    return LatentObservation(env, _encoder(grammar_artifact(grammar_dir, artifact)),
                             with_env=variant in ("latent_env", "latent_hist"))
