"""Configuration of a training run (light: importable by the command line without torch or MuJoCo)."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Literal

from adaptgrasp.checks import require_ints

VARIANTS = ("latent", "latent_env", "visual", "state")
"""Observation variants (paper Sec. 7.1, plus the privileged `state` reference); see learning.variants."""
P_TRANSFORMS = ("linear", "symlog")
"""How p_t feeds the object - TCP displacement (TrainConfig.p_transform; learning.variants.execution_state)."""
E_SCALE = 0.25
"""latent_env's default factor on e at the networks' input (TrainConfig.e_scale; measured in
benchmarks/results/learning_escale_3seeds_100k.json)."""
DEFAULT_GAMMA = 0.9
"""TrainConfig.gamma's default (0.8 before 2026-12-15, with the undiscounted fill: runs saved without a
fill_discount read as that); runs with another discount are their own arm in reports."""
DEFAULT_UTD = 0.5
"""SAC updates per environment step (gradient_steps / n_envs) of the defaults: 4 updates per 8 environment steps."""
VARIANT_ORDER = ("latent_env", "latent", "visual", "state")
"""The order of variants in reports: latent_env first, so paired differences read "latent_env - latent"."""


def label_rank(label: str) -> tuple:
    """Sort key of a run label (see TrainConfig.label): by variant in VARIANT_ORDER, then the options' text."""
    variant = label.split(" ", 1)[0]
    return (VARIANT_ORDER.index(variant) if variant in VARIANT_ORDER else len(VARIANT_ORDER), label)


@dataclass(frozen=True)
class TaskOptions:
    """The benchmark configuration trained on (the rest of TaskConfig keeps its defaults)."""

    randomize_physics: bool = True
    """Draw physics per episode from the paper's ranges (False: nominal physics)."""
    object_ids: tuple[str, ...] = ()
    """Restrict targets to these ids ('family/seed'); empty: the default training pool."""
    gripper_ids: tuple[int, ...] = ()
    """Restrict grippers to these morphology ids; empty: the 100 training morphologies."""
    horizon: int = 50
    object_region: float = 0.1
    """Half-side (m) of the square the target is placed in (0: always at the table centre)."""
    tcp_start_xy: float = 0.1
    """Half-side (m) of the square the TCP starts above (0: right above the table centre)."""
    lift_height: float = 0.08
    """Success height h_lift (m) above the resting height."""
    proprioception: bool = True
    """p_t also holds the finger gap and the TCP height (d_p = 5, or 8 with setpoint_error); False: the
    displacement alone (d_p = 3: 35 / 43-D, needs setpoint_error False), which aliases "closing" with "lifting"
    (see learning.variants)."""
    setpoint_error: bool = True
    """p_t also holds the arm's tracking error, set-point minus TCP (d_p = 8: latent 40-D, latent_env 48-D): without
    it a gripper blocked by the table looks like a free one, and a deterministic policy that keeps pushing down there
    never lifts (runs saved before this default read as False)."""
    fill_discount: float | None = None
    """`RewardWeights.fill_discount` of the success fill. None: train.gamma (resolved by TrainConfig), which pays
    what holding the object on is worth to the learner; 1 pays every remaining step in full, a premium for rushing
    the lift under gamma < 1 (the reward of runs saved before this option)."""
    precision_reward: float = 0.0
    """`RewardWeights.precision`: weight of the sharp reach term 1 - tanh(50 |p|) that pays a centred grasp
    (off-centre grasps slip 4-6x as often; benchmarks/results/grasp_features_latent_env_seed0_100k.json). 0: off."""
    grasp_precision_reward: float = 0.0
    """`RewardWeights.grasp_precision`: the same sharp term paid only while the object is held, so a centred grasp
    earns more than an off-centre one but hovering at the centre earns nothing extra (it did with precision_reward,
    whose policies stalled beside the object). 0: off."""
    touch_penalty: float = 0.0
    """`RewardWeights.touch_penalty`: subtracted per step while a pad touches the object that is not held (one-pad
    bumps, which push or tip the object before the hold). 0: off."""
    closing_descent_penalty: float = 0.0
    """`RewardWeights.closing_descent_penalty`: subtracted x max(0, -a_z) per step while the jaws close on an object
    not yet held (closing while still descending). 0: off."""
    lift_speed_penalty: float = 0.0
    """`RewardWeights.lift_speed_penalty`: subtracted x max(0, a_z - lift_speed_free) per step while the object is
    held (a lift faster than lift_speed_free of full speed, which shakes the object loose: the policies lift at full
    speed, and capping their z command at 0.3 once they hold takes a quarter of their sampled slips,
    benchmarks/results/lift_cap_probe_x1_seeds_3_to_5_300k.json). 0: off."""
    lift_speed_free: float = 0.3
    """`RewardWeights.lift_speed_free`: the share of full lift speed that lift_speed_penalty leaves free."""
    grip_force_scale: float = 1.0
    """A what-if on the task's slip physics, not the benchmark: scales both ends of the grippers' force-limit range
    (`GripperRanges.grip_force`, 2.5-5 N), so each gripper id keeps its draw and its normalized descriptor x_G.
    1: the benchmark (benchmarks/results/grip_force_ceiling.json: the oracles' ceiling at other scales)."""
    max_displacement: float = 0.02
    """`TaskConfig.max_displacement` (m): the TCP displacement of a full-scale action. 0.02 is the benchmark; smaller
    makes a mm-scale correction a larger action, relative to SAC's sampling noise, at the cost of a slower approach."""
    close_radius: float = 0.0
    """`TaskConfig.close_radius` (m): a grasp primitive, not the benchmark (0: off). Until a pad touches the object
    the jaws close only while the object's centre is within this distance of the TCP along the fingers' width, so no
    grasp starts off centre there, where the policy's slips were."""

    def __post_init__(self):
        if self.setpoint_error and not self.proprioception:
            raise ValueError("task.setpoint_error needs task.proprioception; with --no-proprioception also pass "
                             "--no-setpoint-error")
        if self.fill_discount is not None and not (
                isinstance(self.fill_discount, (int, float)) and 0 < self.fill_discount <= 1):
            raise ValueError(f"task.fill_discount must lie in (0, 1], got {self.fill_discount!r}")
        if not (isinstance(self.grip_force_scale, (int, float)) and 0.25 <= self.grip_force_scale <= 10):
            raise ValueError(f"task.grip_force_scale must lie in [0.25, 10], got {self.grip_force_scale!r}")
        if not (isinstance(self.max_displacement, (int, float)) and 0.002 <= self.max_displacement <= 0.1):
            raise ValueError(f"task.max_displacement must lie in [0.002, 0.1] m, got {self.max_displacement!r}")
        if not (isinstance(self.close_radius, (int, float)) and 0 <= self.close_radius <= 0.05):
            raise ValueError(f"task.close_radius must lie in [0, 0.05] m (0: off), got {self.close_radius!r}")
        if not (isinstance(self.lift_speed_free, (int, float)) and 0 <= self.lift_speed_free < 1):
            raise ValueError(f"task.lift_speed_free must lie in [0, 1) (a share of full speed), "
                             f"got {self.lift_speed_free!r}")
        for name in ("precision_reward", "grasp_precision_reward", "touch_penalty", "closing_descent_penalty",
                     "lift_speed_penalty"):
            weight = getattr(self, name)
            if not (isinstance(weight, (int, float)) and 0 <= weight <= 10):
                raise ValueError(f"task.{name} must lie in [0, 10], got {weight!r}")

    def task_config(self):
        from adaptgrasp.sim.grippers import GripperRanges
        from adaptgrasp.sim.task import RewardWeights, TaskConfig

        ranges = GripperRanges().with_grip_force_scaled(self.grip_force_scale)
        return TaskConfig(randomize_physics=self.randomize_physics, object_ids=self.object_ids, gripper_ranges=ranges,
                          gripper_ids=self.gripper_ids, horizon=self.horizon, object_region=self.object_region,
                          tcp_start_xy=self.tcp_start_xy, lift_height=self.lift_height,
                          proprioception=self.proprioception, setpoint_error=self.setpoint_error,
                          max_displacement=float(self.max_displacement), close_radius=float(self.close_radius),
                          reward_weights=RewardWeights(fill_discount=float(self.fill_discount or 1.0),
                                                       precision=float(self.precision_reward),
                                                       grasp_precision=float(self.grasp_precision_reward),
                                                       touch_penalty=float(self.touch_penalty),
                                                       closing_descent_penalty=float(self.closing_descent_penalty),
                                                       lift_speed_penalty=float(self.lift_speed_penalty),
                                                       lift_speed_free=float(self.lift_speed_free)))


@dataclass(frozen=True)
class TrainConfig:
    """One SAC run: the paper's SAC (automatic entropy tuning, lr 3e-4) with the short-horizon settings that make
    dense-reward grasping learn fast (ManiSkill's SAC baseline style: tau 0.01, 8 environments, 0.5 updates per
    environment step; gamma 0.9 with the success fill discounted to match)."""

    variant: Literal["latent", "latent_env", "visual", "state"] = "latent_env"
    """Observation variant: latent ([z_0||p_t], 40-D), latent_env ([z_0||p_t||e], 48-D), visual, state (privileged)."""
    seed: int = 0
    total_steps: int = 300_000
    """Environment steps (summed over the vectorized environments)."""
    grammar: str = "outputs/grammar"
    """A finished `adaptgrasp grammar fit` folder (latent variants only)."""
    n_envs: int = 8
    """Environments, stepped in one worker process beside the learner."""
    gradient_steps: int = 4
    """SAC updates per vectorized step (update-to-data ratio gradient_steps / n_envs)."""
    overlap_updates: bool = False
    """Run each vectorized step's SAC updates while the worker process steps the environments, instead of after the
    step (`learning.train.UpdatesWhileStepping`): the learner stops waiting for the worker, whose share of a run
    alone's wall clock is ~18 % at 300k. The one change to SAC: a step's updates sample the replay buffer before that
    step's own transitions are in it (they are sampled from the next step on). Measured on a 2-core AMD EPYC: x1.29
    steps/s on 1 torch thread, none on 2, where the second thread and the worker share the cores
    (benchmarks/results/overlap_updates_speed.json). Off: SB3's order, which every measured learning run used."""
    learning_rate: float = 3e-4
    learning_rate_final: float | None = None
    """With lr_decay_from: the learning rate (actor, critics, entropy coefficient) falls linearly from learning_rate
    at step lr_decay_from to this at total_steps; None: constant, as in the paper."""
    lr_decay_from: int = 0
    """The environment step where the learning-rate decay to learning_rate_final starts."""
    batch_size: int = 256
    buffer_size: int = 500_000
    learning_starts: int = 1_000
    """Environment steps before the first update (the oracle episodes are in the buffer already)."""
    gamma: float = DEFAULT_GAMMA
    """Discount. The dense reward pays progress every step, so a short effective horizon (~10 steps) learns faster
    than SB3's 0.99 (see SPEC sec. 6); 0.9 with task.fill_discount = gamma learned faster than ManiSkill's 0.8 with
    the undiscounted fill (benchmarks/results/learning_probes_fill_discount.json)."""
    tau: float = 0.01
    n_steps: int = 1
    """n-step returns (SB3's NStepReplayBuffer); 1: SAC's one-step target. Not for the visual variant."""
    target_entropy: float = -1.0
    """Entropy target of the automatic tuning, per action dimension (SB3's "auto" is -1); lower lets the policy
    become more precise late in training (its training episodes are what the success metrics count)."""
    grip_target_entropy: float | None = None
    """Entropy target of the grip dimension alone, with a temperature of its own (`learning.split_entropy`); the
    motion dimensions then keep target_entropy per dimension and their own temperature. None: SAC's one target and
    temperature for all dimensions. Lower makes the sampled grip command, under which training success is counted,
    steadier while the object is held, without taking exploration from the motion. Not for the visual variant."""
    held_target_entropy: float | None = None
    """Entropy target per dimension on the states that hold the object (the environment's `is_grasped`), with a
    temperature of its own (`learning.split_entropy`), for the dimensions target_entropy covers (all, or the
    motion's with grip_target_entropy); the other states keep target_entropy (and its schedule). None: one target in
    every state. Lower takes the sampling noise out of the lift, where it shakes the object loose, and leaves it
    where it finds the object. Needs n_steps = 1."""
    target_entropy_final: float | None = None
    """With target_entropy_from: the entropy target per action dimension (the motion's only, with
    grip_target_entropy) moves linearly from target_entropy at step target_entropy_from to this at target_entropy_until
    (default total_steps). Lower takes SAC's sampling noise out of the training episodes once the policy needs little
    exploration (the motion's noise is what doubles the slips of sampled episodes); None: constant."""
    target_entropy_from: int = 0
    """The environment step where the entropy target starts moving to target_entropy_final."""
    target_entropy_until: int | None = None
    """The environment step where the entropy target reaches target_entropy_final and stays there; None: at
    total_steps (an extended run then stretches the ramp, as the learning rate's decay)."""
    net_arch: tuple[int, ...] = (256, 256)
    demo_episodes: int = 200
    """Scripted-oracle episodes (half with action noise) added to the replay buffer before learning, seen through
    the variant's observation (`adaptgrasp.learning.demos`), ~5k transitions; 0: plain SAC. Every variant gets
    the same episodes."""
    z_encoder: Literal["own", "latent"] = "own"
    """Which grammar artifact encodes z_0 for latent_env: 'own' (its fusion model saw e, Eq. obs_latent_env) or
    'latent' (the e-free one: an ablation that separates e in the observation from e in the encoder)."""
    e_scale: float | None = None
    """Factor on e at the networks' input (latent_env and state, the variants whose observation holds e;
    `adaptgrasp.learning.context`); None: the variant's default, E_SCALE = 0.25 for latent_env (1 elsewhere).
    Below 1 lets SAC start from a network that leans on z_0 and p_t and grow its use of e as the losses ask: at 100k
    steps over 3 seeds, 0.25 lifts latent_env from 0.50 to 0.74 rolling success at 40k and to latent's level on
    every evaluation shift but the slippery-heavy corner. 1 is the paper's plain input (the default before this
    option, so runs saved without it read as 1). The observation itself (what evaluation shifts and records) keeps
    e unscaled."""
    e_inputs: Literal["both", "critic", "gated"] = "both"
    """How the latent_env networks read the e block: 'both' (actor and critics, Eq. obs_latent_env), 'critic' (the
    actor sees it multiplied by 0 and acts on [z_0 || p_t]; an asymmetric ablation,
    `adaptgrasp.learning.context.CriticOnlyContextPolicy`) or 'gated' (the critics as in 'both', the actor through a
    learned scalar gate that starts at 0: it starts on [z_0 || p_t] and lets e in as far as its loss asks;
    `GatedContextPolicy`). latent_env's own z_0 carries e too (measured: told a wrong e, the 'critic' arm loses as
    much as the default), so only with z_encoder='latent' does the actor start from latent's input."""
    e_observed: Literal["true", "stale"] = "true"
    """The e latent_env sees, in the observation and in its encoder: 'true', or 'stale' (every episode sees the
    previous episode's e, drawn independently of its own physics: a control that keeps e's marginal distribution
    and removes its content, to tell what the 8 extra inputs cost from what their information is worth)."""
    p_transform: Literal["linear", "symlog"] = "linear"
    """How p_t feeds the object - TCP displacement: 'linear' (decimetres, like the rest of p_t) or 'symlog'
    (sign(p) ln(1 + |p| / 5 mm): 1 mm reads 0.18 instead of 0.01, so the last millimetres of a grasp move the
    networks as much as the approach's decimetres; `learning.variants.P_SYMLOG_UNIT`). Runs saved without it read as
    'linear'."""
    visual_features: int = 32
    """d_v of the visual variant's CNN."""
    image_shift: int = 0
    """Visual only: DrQ's random-shift augmentation of the snapshots SAC samples, up to +-image_shift pixels of the
    64-pixel image (DrQ: 4 of 84); 0: none, as in the paper. Acting and evaluation see the snapshot unshifted."""
    snapshot_group: int = 1
    """Visual only: transitions per episode in a SAC batch (`learning.visual.SnapshotReplayBuffer.sample_episodes`):
    batch_size / snapshot_group episodes, snapshot_group transitions of each, so the CNNs run on that many snapshots
    instead of batch_size. Every transition keeps its chance of a place in the batch; the batch's transitions are no
    longer independent. 1: SB3's independent transitions."""
    eval_every: int = 20_000
    eval_episodes: int = 50
    checkpoint_every: int = 50_000
    task: TaskOptions = field(default_factory=TaskOptions)

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {list(VARIANTS)}, got {self.variant!r}")
        require_ints("train", self, {"seed": 0, "total_steps": 1, "n_envs": 1, "gradient_steps": 1, "batch_size": 1,
                                     "buffer_size": 1, "learning_starts": 0, "demo_episodes": 0, "visual_features": 1,
                                     "image_shift": 0, "snapshot_group": 1, "lr_decay_from": 0,
                                     "target_entropy_from": 0, "eval_every": 1, "eval_episodes": 1,
                                     "checkpoint_every": 1, "n_steps": 1})
        if not isinstance(self.overlap_updates, bool):
            raise ValueError(f"train.overlap_updates must be true or false, got {self.overlap_updates!r}")
        if self.z_encoder not in ("own", "latent"):
            raise ValueError(f"train.z_encoder must be 'own' or 'latent', got {self.z_encoder!r}")
        if self.z_encoder != "own" and self.variant != "latent_env":
            raise ValueError(f"train.z_encoder {self.z_encoder!r} is for the latent_env variant only")
        if self.e_inputs not in ("both", "critic", "gated"):
            raise ValueError(f"train.e_inputs must be 'both', 'critic' or 'gated', got {self.e_inputs!r}")
        if self.e_inputs != "both" and self.variant != "latent_env":
            raise ValueError(f"train.e_inputs {self.e_inputs!r} is for the latent_env variant only")
        if self.e_observed not in ("true", "stale"):
            raise ValueError(f"train.e_observed must be 'true' or 'stale', got {self.e_observed!r}")
        if self.e_observed != "true" and self.variant != "latent_env":
            raise ValueError(f"train.e_observed {self.e_observed!r} is for the latent_env variant only")
        if self.p_transform not in P_TRANSFORMS:
            raise ValueError(f"train.p_transform must be one of {list(P_TRANSFORMS)}, got {self.p_transform!r}")
        if self.task.fill_discount is None:  # resolved here too: a saved config names the reward its run had
            object.__setattr__(self, "task", dataclasses.replace(self.task, fill_discount=self.gamma))
        if self.e_scale is None:  # resolved here, so a saved config names the factor its run used
            object.__setattr__(self, "e_scale", E_SCALE if self.variant == "latent_env" else 1.0)
        if not (0 < self.e_scale <= 10):
            raise ValueError(f"train.e_scale must lie in (0, 10], got {self.e_scale}")
        if self.e_scale != 1.0 and self.variant not in ("latent_env", "state"):
            raise ValueError(f"train.e_scale {self.e_scale} is for the latent_env and state variants only (the others "
                             "have no e in their observation)")
        if self.n_steps > 20:
            raise ValueError(f"train.n_steps must lie in [1, 20], got {self.n_steps}")
        if self.n_steps > 1 and self.variant == "visual":
            raise ValueError("train.n_steps must be 1 for the visual variant (its snapshot replay buffer has "
                             "one-step targets only)")
        if self.image_shift > 16:
            raise ValueError(f"train.image_shift must lie in [0, 16] pixels, got {self.image_shift}")
        if self.image_shift and self.variant != "visual":
            raise ValueError(f"train.image_shift {self.image_shift} is for the visual variant only (it shifts the "
                             "snapshot image)")
        if self.snapshot_group != 1:
            if self.variant != "visual":
                raise ValueError(f"train.snapshot_group {self.snapshot_group} is for the visual variant only (it "
                                 "groups the transitions that share a snapshot)")
            if self.snapshot_group > 64 or self.batch_size % self.snapshot_group:
                raise ValueError(f"train.snapshot_group must lie in [1, 64] and divide train.batch_size = "
                                 f"{self.batch_size}, got {self.snapshot_group}")
        if not (-50 <= self.target_entropy <= 10):
            raise ValueError(f"train.target_entropy (per action dimension) must lie in [-50, 10], "
                             f"got {self.target_entropy}")
        if self.target_entropy_final is None:
            if self.target_entropy_from:
                raise ValueError("train.target_entropy_from needs train.target_entropy_final (the target it moves to)")
        elif not (-50 <= self.target_entropy_final <= 10):
            raise ValueError(f"train.target_entropy_final (per action dimension) must lie in [-50, 10] (or be None), "
                             f"got {self.target_entropy_final}")
        if not (0 <= self.target_entropy_from < self.total_steps):
            raise ValueError(f"train.target_entropy_from must lie in [0, total_steps = {self.total_steps}), "
                             f"got {self.target_entropy_from}")
        if (until := self.target_entropy_until) is not None:
            if self.target_entropy_final is None:
                raise ValueError("train.target_entropy_until needs train.target_entropy_final (the target it reaches)")
            if isinstance(until, bool) or not isinstance(until, int) or \
                    not (self.target_entropy_from < until <= self.total_steps):
                raise ValueError(f"train.target_entropy_until must be an integer in (target_entropy_from = "
                                 f"{self.target_entropy_from}, total_steps = {self.total_steps}] (or None), "
                                 f"got {until!r}")
        if self.grip_target_entropy is not None and self.variant == "visual":
            raise ValueError("train.grip_target_entropy is not for the visual variant (its update sums the "
                             "log-probability over the action dimensions)")
        for name in ("grip_target_entropy", "held_target_entropy"):  # the targets with a temperature of their own
            if (value := getattr(self, name)) is None:
                continue
            if not (-50 <= value <= 10):
                raise ValueError(f"train.{name} must lie in [-50, 10] (or be None), got {value}")

        if self.held_target_entropy is not None and self.n_steps != 1:
            raise ValueError(f"train.held_target_entropy needs train.n_steps = 1 (one-step returns), "
                             f"got {self.n_steps}")
        if self.n_envs > 64:
            raise ValueError(f"train.n_envs must lie in [1, 64], got {self.n_envs}")
        if not (0 < self.learning_rate <= 1):
            raise ValueError(f"train.learning_rate must lie in (0, 1], got {self.learning_rate}")
        if self.learning_rate_final is None:
            if self.lr_decay_from:
                raise ValueError("train.lr_decay_from needs train.learning_rate_final (the rate the decay ends at)")
        elif not (0 < self.learning_rate_final <= self.learning_rate):
            raise ValueError(f"train.learning_rate_final must lie in (0, learning_rate = {self.learning_rate:g}], "
                             f"got {self.learning_rate_final}")
        if not (0 <= self.lr_decay_from < self.total_steps):
            raise ValueError(f"train.lr_decay_from must lie in [0, total_steps = {self.total_steps}), "
                             f"got {self.lr_decay_from}")
        if not (0 < self.gamma < 1) or not (0 < self.tau <= 1):
            raise ValueError(f"train.gamma must lie in (0, 1) and train.tau in (0, 1], got {self.gamma}, {self.tau}")
        if not self.net_arch or any(w < 1 for w in self.net_arch):
            raise ValueError(f"train.net_arch must be positive layer widths, got {self.net_arch!r}")

    @property
    def encoder_artifact(self) -> str | None:
        """The grammar artifact z_0 comes from (None: the variant has no z_0)."""
        if self.variant not in ("latent", "latent_env"):
            return None
        return self.variant if self.z_encoder == "own" else self.z_encoder

    @property
    def label(self) -> str:
        """The arm this run belongs to in reports: the variant, plus the options that change its inputs, its reward,
        its discount or how SAC learns (update-to-data ratio, entropy target, n-step returns) when they are not the
        defaults (e.g. 'latent_env (e_scale 1)'), so such runs are never
        averaged with the variant's default runs."""
        default_scale = E_SCALE if self.variant == "latent_env" else 1.0
        fill = self.task.fill_discount
        fill_option = [] if fill == self.gamma else ["undiscounted fill"] if fill == 1.0 else \
            [f"fill_discount {fill:g}"]
        options = ([f"z_encoder {self.z_encoder}"] if self.z_encoder != "own" else []) + \
            ([f"e_scale {self.e_scale:g}"] if self.e_scale != default_scale else []) + \
            (["e to critic only"] if self.e_inputs == "critic" else []) + \
            (["e gated into actor"] if self.e_inputs == "gated" else []) + \
            (["stale e"] if self.e_observed == "stale" else []) + \
            ([f"p_t {self.p_transform}"] if self.p_transform != "linear" else []) + \
            ([f"image shift {self.image_shift}"] if self.image_shift else []) + \
            ([f"{self.snapshot_group} transitions per snapshot in a batch"] if self.snapshot_group != 1 else []) + \
            ([] if self.task.setpoint_error else ["no setpoint_error"]) + \
            ([f"gamma {self.gamma:g}"] if self.gamma != DEFAULT_GAMMA else []) + fill_option + \
            ([f"UTD {utd:g}"] if (utd := self.gradient_steps / self.n_envs) != DEFAULT_UTD else []) + \
            ([f"target entropy {self.target_entropy:g} to {f:g} from {self.target_entropy_from / 1000:g}k"
              + (f" to {u / 1000:g}k" if (u := self.target_entropy_until) is not None else "")]
             if (f := self.target_entropy_final) is not None else
             [f"target entropy {self.target_entropy:g}"] if self.target_entropy != -1.0 else []) + \
            ([f"grip target entropy {g:g}"] if (g := self.grip_target_entropy) is not None else []) + \
            ([f"held target entropy {h:g}"] if (h := self.held_target_entropy) is not None else []) + \
            ([f"lr to {f:g} from {self.lr_decay_from / 1000:g}k"] if (f := self.learning_rate_final) else []) + \
            ([f"{self.n_steps}-step returns"] if self.n_steps != 1 else []) + \
            (["overlapped updates"] if self.overlap_updates else []) + \
            ([f"precision reward {self.task.precision_reward:g}"] if self.task.precision_reward else []) + \
            ([f"grasp precision reward {w:g}"] if (w := self.task.grasp_precision_reward) else []) + \
            ([f"touch penalty {w:g}"] if (w := self.task.touch_penalty) else []) + \
            ([f"closing descent penalty {w:g}"] if (w := self.task.closing_descent_penalty) else []) + \
            ([f"lift speed penalty {w:g} above {self.task.lift_speed_free:g}"] if (w := self.task.lift_speed_penalty)
             else []) + \
            ([f"grip force x{f:g}"] if (f := self.task.grip_force_scale) != 1.0 else []) + \
            ([f"max displacement {1000 * d:g} mm"] if (d := self.task.max_displacement) != 0.02 else []) + \
            ([f"close radius {1000 * r:g} mm"] if (r := self.task.close_radius) else [])
        return self.variant + (f" ({', '.join(options)})" if options else "")

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def differences(self, other: TrainConfig, ignore: tuple[str, ...] = ("total_steps",)) -> list[str]:
        """The settings in which `other` differs from this config, task options as `task.<name>`: what a run folder
        saved with one config would silently mix into a run with the other."""
        def flat(d: dict, prefix: str = "") -> dict:
            return {k2: v2 for k, v in d.items()
                    for k2, v2 in (flat(v, f"{prefix}{k}.").items() if isinstance(v, dict) else [(prefix + k, v)])}
        mine, theirs = flat(self.to_dict()), flat(other.to_dict())
        return sorted(k for k in set(mine) | set(theirs) if k not in ignore and mine.get(k) != theirs.get(k))

    @classmethod
    def from_options(cls, options: dict) -> TrainConfig:
        """A config from plain options (JSON/TOML lists as tuples, `task` as a dict); unset fields take their
        defaults, e_scale the variant's."""
        tuples = lambda d: {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}  # noqa: E731
        options = dict(options)
        task = TaskOptions(**tuples(options.pop("task", {})))
        return cls(**tuples(options), task=task)

    @classmethod
    def from_dict(cls, saved: dict) -> TrainConfig:
        """The inverse of to_dict, e.g. for a run folder's config.json: a setting the saved run predates is read as
        what that run ran with (its default then)."""
        saved = dict(saved)
        if "e_scale" not in saved and saved.get("variant") == "latent_env":
            saved["e_scale"] = 1.0  # written before the option existed: e entered unscaled
        task = dict(saved.get("task", {}))
        if "setpoint_error" not in task:
            task["setpoint_error"] = False  # written before the option existed (or while it defaulted to False)
        if "fill_discount" not in task:  # written before the option existed: the undiscounted fill, gamma 0.8
            task["fill_discount"] = 1.0
            saved.setdefault("gamma", 0.8)
        saved["task"] = task
        return cls.from_options(saved)
