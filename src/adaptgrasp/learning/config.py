"""Configuration of a training run. Its defaults are the recommended configuration: `adaptgrasp train` with no
options trains what the project's results were measured with (docs/learning.md)."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Literal

from adaptgrasp.checks import require_ints
from adaptgrasp.sim import rewards

VARIANTS = ("latent", "latent_env", "visual", "state", "state_blind", "latent_hist", "latent_window")
"""Observation variants (paper Sec. 7.1, plus the privileged `state` reference and `state_blind`, the same without
e); see learning.variants."""
VARIANT_ORDER = ("latent_env", "latent_hist", "latent_window", "latent", "visual", "state", "state_blind")
"""The order of variants in reports: latent_env first, so paired differences read "latent_env - latent"."""
E_SCALE = 0.25
"""latent_env's default factor on e at the networks' input (TrainConfig.e_scale)."""
BOOKKEEPING = ("seed", "total_steps", "grammar", "eval_every", "eval_episodes", "checkpoint_every")
"""TrainConfig fields that do not change what a run learns: runs differing only in these are one arm in reports."""


def label_rank(label: str) -> tuple:
    """Sort key of a run label (see TrainConfig.label): by variant in VARIANT_ORDER, then the options' text."""
    variant = label.split(" ", 1)[0]
    return (VARIANT_ORDER.index(variant) if variant in VARIANT_ORDER else len(VARIANT_ORDER), label)


@dataclass(frozen=True)
class TaskOptions:
    """The training task, and restrictions of it for small problems and tests; left unset, the task is exactly
    what `gym.make(id)` gives."""

    id: str = "adaptgrasp/GraspLift-v0"
    """adaptgrasp/GraspLift-v0, adaptgrasp/GraspLiftSpace-v1 or its superseded -v0 (`sim.tasks.TASK_IDS`)."""
    randomize_physics: bool = True
    """Draw physics per episode from the task's ranges (False: nominal physics)."""
    object_families: tuple[str, ...] = ()
    """Target families (`sim.objects`); empty: the task's."""
    object_ids: tuple[str, ...] = ()
    """Only these targets ('family/seed'); empty: all."""
    gripper_ids: tuple[int, ...] = ()
    """Only these gripper morphology ids; empty: all."""
    object_region: float | None = None
    """Half-side (m) of the target's square; None: the task's."""
    tcp_start_xy: float | None = None
    """Half-side (m) of the TCP's start square."""


@dataclass(frozen=True)
class VisualOptions:
    """The visual variant's CNN and its SAC batches."""

    features: int = 32
    """d_v, the CNN's output size."""
    image_shift: int = 4
    """DrQ's random shift of the sampled snapshots, up to +-this many pixels of 64 (0: none, as in the paper)."""
    snapshot_group: int = 4
    """Transitions per episode in a SAC batch, so the CNNs run on batch_size / this snapshots (1: independent)."""


@dataclass(frozen=True)
class TrainConfig:
    """One SAC run: the paper's SAC (automatic entropy tuning, lr 3e-4 at the start) with ManiSkill's short-horizon
    settings (8 environments, 0.5 updates per environment step, tau 0.01), annealed learning rate and entropy
    targets, and the benchmark's reward terms."""

    variant: Literal["latent", "latent_env", "visual", "state", "state_blind", "latent_hist",
                     "latent_window"] = "latent_env"
    """The observation (`learning.variants`)."""
    seed: int = 0
    total_steps: int = 300_000
    """Environment steps (summed over the environments)."""
    grammar: str = "outputs/grammar"
    """A finished `adaptgrasp grammar fit` folder (latent variants only)."""
    reward: dict[str, float] = field(default_factory=lambda: dict(rewards.DEFAULT_WEIGHTS))
    """Weight of each reward term (`adaptgrasp.sim.rewards`; negative: a penalty)."""
    n_envs: int = 8
    """Environments, stepped in one worker process beside the learner."""
    gradient_steps: int = 4
    """SAC updates per vectorized step (update-to-data ratio gradient_steps / n_envs)."""
    batch_size: int = 256
    buffer_size: int = 500_000
    learning_starts: int = 1_000
    """Environment steps before the first update (the oracle episodes are in the buffer already)."""
    demo_episodes: int = 200
    """The task's oracle episodes (half noisy) put in the replay buffer first; 0: plain SAC."""
    gamma: float = rewards.DEFAULT_DISCOUNT
    """Discount; the success fill of the reward is discounted by it too."""
    tau: float = 0.01
    learning_rate: float = 3e-4
    learning_rate_final: float | None = 3e-5
    """The learning rate falls linearly to this from step anneal_from x total_steps to the end; None: constant."""
    target_entropy: float = -1.0
    """Entropy target per action dimension of SAC's automatic tuning (SB3's 'auto' is -1)."""
    target_entropy_final: float | None = -3.0
    """The entropy target moves linearly to this from anneal_from x total_steps to the end; None: constant."""
    held_target_entropy: float | None = -3.0
    """Entropy target per dimension on the states that hold the object, with a temperature of its own; None: one
    target for all states."""
    anneal_from: float = 1 / 3
    """The share of total_steps after which the learning rate and the entropy target start their linear anneal."""
    net_arch: tuple[int, ...] = (256, 256)
    e_scale: float | None = None
    """Factor on e at the networks' input (latent_env, state); None: 0.25 for latent_env, 1 for state."""
    visual: VisualOptions = field(default_factory=VisualOptions)
    task: TaskOptions = field(default_factory=TaskOptions)
    eval_every: int = 20_000
    eval_episodes: int = 50
    checkpoint_every: int = 50_000

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"train.variant must be one of {list(VARIANTS)}, got {self.variant!r}")
        require_ints("train", self, {"seed": 0, "total_steps": 1, "n_envs": 1, "gradient_steps": 1, "batch_size": 1,
                                     "buffer_size": 1, "learning_starts": 0, "demo_episodes": 0, "eval_every": 1,
                                     "eval_episodes": 1, "checkpoint_every": 1})
        require_ints("train.visual", self.visual, {"features": 1, "image_shift": 0, "snapshot_group": 1})
        object.__setattr__(self, "reward", rewards.check_weights(self.reward, "train.reward"))
        if self.n_envs > 64:
            raise ValueError(f"train.n_envs must lie in [1, 64], got {self.n_envs}")
        if not (0 < self.gamma < 1) or not (0 < self.tau <= 1):
            raise ValueError(f"train.gamma must lie in (0, 1) and train.tau in (0, 1], got {self.gamma}, {self.tau}")
        if not (0 < self.learning_rate <= 1):
            raise ValueError(f"train.learning_rate must lie in (0, 1], got {self.learning_rate}")
        if self.learning_rate_final is not None and not (0 < self.learning_rate_final <= self.learning_rate):
            raise ValueError(f"train.learning_rate_final must lie in (0, learning_rate = {self.learning_rate:g}] "
                             f"(or be None), got {self.learning_rate_final}")
        if not (isinstance(self.anneal_from, (int, float)) and 0 <= self.anneal_from < 1):
            raise ValueError(f"train.anneal_from must lie in [0, 1) (a share of total_steps), got {self.anneal_from!r}")
        for name in ("target_entropy", "target_entropy_final", "held_target_entropy"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and -50 <= value <= 10):
                raise ValueError(f"train.{name} (per action dimension) must lie in [-50, 10], got {value}")
        if not self.net_arch or any(w < 1 for w in self.net_arch):
            raise ValueError(f"train.net_arch must be positive layer widths, got {self.net_arch!r}")
        if self.e_scale is not None and not (0 < self.e_scale <= 10):
            raise ValueError(f"train.e_scale must lie in (0, 10] (or be None), got {self.e_scale}")
        if self.input_e_scale != 1.0 and self.variant not in ("latent_env", "latent_hist", "state"):
            raise ValueError(f"train.e_scale {self.e_scale} is for the latent_env and state variants only (the others "
                             "have no e in their observation)")
        v = self.visual
        if v.image_shift > 16:
            raise ValueError(f"train.visual.image_shift must lie in [0, 16] pixels, got {v.image_shift}")
        if v.snapshot_group > 64 or self.batch_size % v.snapshot_group:
            raise ValueError(f"train.visual.snapshot_group must lie in [1, 64] and divide train.batch_size = "
                             f"{self.batch_size}, got {v.snapshot_group}")
        t = self.task
        from adaptgrasp.sim.objects import FAMILIES
        from adaptgrasp.sim.tasks import task_config

        task_config(t.id, "train.task.id")
        unknown = [f for f in t.object_families if f not in FAMILIES]
        if unknown:
            raise ValueError(f"train.task.object_families {unknown}: accepted {list(FAMILIES)}")
        for name in ("object_region", "tcp_start_xy"):
            value = getattr(t, name)
            if value is not None and not (isinstance(value, (int, float)) and 0 <= value <= 0.2):
                raise ValueError(f"train.task.{name} must lie in [0, 0.2] m (or be None), got {value!r}")

    @property
    def input_e_scale(self) -> float:
        """The factor on e at the networks' input: e_scale, or the variant's default."""
        if self.e_scale is not None:
            return self.e_scale
        return E_SCALE if self.variant in ("latent_env", "latent_hist") else 1.0

    @property
    def encoder_artifact(self) -> str | None:
        """The grammar artifact z_0 comes from (None: the variant has no z_0)."""
        if self.variant in ("latent_hist", "latent_window"):  # no e at deployment: z_0 must not depend on it
            return "latent"
        return self.variant if self.variant in ("latent", "latent_env") else None

    def task_config(self):
        """The task this run trains on, before the variant's needs (`learning.variants.variant_task_config`): with
        default options, exactly `gym.make(task.id)`'s."""
        from adaptgrasp.sim.tasks import task_config

        t = self.task
        placement = {name: getattr(t, name) for name in ("object_region", "tcp_start_xy")
                     if getattr(t, name) is not None}
        if t.object_families:
            placement["object_families"] = t.object_families
        return task_config(t.id).replace(randomize_physics=t.randomize_physics, object_ids=t.object_ids,
                                         gripper_ids=t.gripper_ids, reward_weights=self.reward,
                                         fill_discount=self.gamma, **placement)

    @property
    def label(self) -> str:
        """The arm this run belongs to in reports: the variant, plus every learning setting that differs from the
        variant's defaults (e.g. 'latent_env (gamma=0.95, reward.touch=0)'), so such runs are never averaged with
        the default runs."""
        options = [f"{name}={_short(value)}" for name, value in self._flat().items()
                   if name.split(".")[0] not in BOOKKEEPING and value != _DEFAULTS[self.variant].get(name)
                   and not (self.variant != "visual" and name.startswith("visual."))]
        return self.variant + (f" ({', '.join(options)})" if options else "")

    def _flat(self) -> dict:
        return _flat(self.to_dict())

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def differences(self, other: TrainConfig, ignore: tuple[str, ...] = ("total_steps",)) -> list[str]:
        """The settings in which `other` differs from this config (nested ones as `task.<name>`): what a run folder
        saved with one config would silently mix into a run with the other."""
        mine, theirs = self._flat(), other._flat()
        return sorted(k for k in set(mine) | set(theirs) if k not in ignore and mine.get(k) != theirs.get(k))

    @classmethod
    def from_options(cls, options: dict) -> TrainConfig:
        """A config from plain options (JSON/TOML: lists as tuples, `task` and `visual` as dicts, `reward` a partial
        mapping over the default weights); unset fields take their defaults, e_scale the variant's."""
        tuples = lambda d: {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}  # noqa: E731
        options = dict(options)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(f"unknown training setting(s) {unknown}; accepted: {sorted(known)}")
        nested = {"task": TaskOptions, "visual": VisualOptions}
        for name, kind in nested.items():
            given = options.get(name, {})
            if isinstance(given, dict):
                fields = {f.name for f in dataclasses.fields(kind)}
                if bad := sorted(set(given) - fields):
                    raise ValueError(f"unknown train.{name} setting(s) {bad}; accepted: {sorted(fields)}")
                options[name] = kind(**tuples(given))
        return cls(**tuples(options))

    @classmethod
    def from_dict(cls, saved: dict) -> TrainConfig:
        """The inverse of to_dict, e.g. for a run folder's config.json; a folder saved by an earlier version with
        settings that no longer exist is refused, naming them."""
        try:
            return cls.from_options(saved)
        except (TypeError, ValueError) as error:
            raise ValueError(f"a run configuration this version cannot read ({error}); runs saved before the "
                             "consolidation of 2026-12-25 need the adaptgrasp that wrote them (see docs/"
                             "learning.md, 'Removed options')") from None


def _flat(d: dict, prefix: str = "") -> dict:
    """Nested settings as 'outer.inner' keys."""
    return {k2: v2 for k, v in d.items()
            for k2, v2 in (_flat(v, f"{prefix}{k}.").items() if isinstance(v, dict) else [(prefix + k, v)])}


def _short(value) -> str:
    if isinstance(value, str):
        return value.removeprefix("adaptgrasp/")  # task ids: 'task.id=GraspLiftSpace-v1'
    return f"{value:g}" if isinstance(value, float) else str(value)


_DEFAULTS = {variant: TrainConfig(variant=variant)._flat() for variant in VARIANTS}
"""Each variant's default settings, flattened (what TrainConfig.label compares with)."""
