"""GraspLift-v0's dense reward as named terms (MuJoCo Playground's style): reward = sum_k w_k term_k.

Each term is one function of the step's `StepOutcome` and lies in [0, 1]; its docstring is its documentation. A
penalty is a term with a negative weight. The weights are one mapping (`TaskConfig.reward_weights`, and
`adaptgrasp train --reward.NAME W`), with the defaults of `TERMS`. Every raw term is reported in
`info["reward_terms"]`.

The shaping is ours: the paper fixes none ("identical reward shaping" across variants). The default weights are
those measured best at grip x1 (docs/learning.md, "The recommended configuration"); the success fill keeps ending
early from ever earning less than holding the object up to the horizon would.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import NamedTuple

DEFAULT_DISCOUNT = 0.9
"""The success fill's default discount: `adaptgrasp train`'s default gamma (TrainConfig.gamma), which sets the fill's
discount to its own."""
LIFT_SPEED_FREE = 0.3
"""The share of full lift speed a held object may rise at before `lift_speed` charges for it."""


class StepOutcome(NamedTuple):
    """What the reward terms read, computed once per control step by the task."""

    distance: float
    """|p|: object centre to TCP (m)."""
    held: bool
    """Both pads hold the object while the fingers squeeze."""
    lift_fraction: float
    """Object rise above its resting height, as a fraction of the success height, clipped to [0, 1]."""
    success: bool
    """The episode succeeds on this step."""
    touching: bool
    """A pad touches the object."""
    closing_descent: float
    """max(0, -a_z) when the jaws close on this step, else 0 (a_z: the clipped z command)."""
    lift_command: float
    """a_z, the clipped z command of this step."""


def reach(s: StepOutcome) -> float:
    """1 - tanh(10 |p|): brings the TCP to the object."""
    return 1.0 - math.tanh(10.0 * s.distance)


def grasp_precision(s: StepOutcome) -> float:
    """held x (1 - tanh(50 |p|)): a centred grasp (half value at 11 mm off centre), paid only while held, so
    hovering at the centre earns nothing (off-centre grasps slip several times as often)."""
    return (1.0 - math.tanh(50.0 * s.distance)) if s.held else 0.0


def grasp(s: StepOutcome) -> float:
    """1 while both pads hold the object."""
    return float(s.held)


def lift(s: StepOutcome) -> float:
    """held x the fraction of the success height reached."""
    return s.lift_fraction if s.held else 0.0


def success(s: StepOutcome) -> float:
    """1 on the step the episode succeeds (then the success fill is paid too, see `dense_reward`)."""
    return float(s.success)


def touch(s: StepOutcome) -> float:
    """1 while a pad touches the object that is not held: one-pad bumps, which push or tip it before the hold."""
    return 0.0 if s.held else float(s.touching)


def closing_descent(s: StepOutcome) -> float:
    """max(0, -a_z) while the jaws close on an object not yet held: closing while still descending."""
    return 0.0 if s.held else s.closing_descent


def lift_speed(s: StepOutcome) -> float:
    """held x max(0, a_z - LIFT_SPEED_FREE): a lift faster than that share of full speed, which shakes the object
    loose."""
    return max(0.0, s.lift_command - LIFT_SPEED_FREE) if s.held else 0.0


class Term(NamedTuple):
    fn: Callable[[StepOutcome], float]
    weight: float
    """The default weight."""


TERMS: dict[str, Term] = {
    "reach": Term(reach, 1.0),
    "grasp_precision": Term(grasp_precision, 2.0),
    "grasp": Term(grasp, 1.0),
    "lift": Term(lift, 2.0),
    "success": Term(success, 10.0),
    "touch": Term(touch, -1.5),
    "closing_descent": Term(closing_descent, -3.0),
    "lift_speed": Term(lift_speed, -3.0),
}
"""The dense reward's terms and their default weights, in summation order."""
DEFAULT_WEIGHTS: dict[str, float] = {name: term.weight for name, term in TERMS.items()}
MAX_WEIGHT = 100.0
"""|w| bound of every weight."""


def check_weights(weights: Mapping[str, float], where: str = "reward_weights") -> dict[str, float]:
    """The full weight mapping: `weights` over DEFAULT_WEIGHTS; unknown names and non-finite or out-of-range values
    are refused, naming the term."""
    unknown = sorted(set(weights) - set(TERMS))
    if unknown:
        raise ValueError(f"{where}: unknown reward term(s) {unknown}; accepted: {list(TERMS)}")
    for name, value in weights.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or abs(value) > MAX_WEIGHT:
            raise ValueError(f"{where}.{name} must be a finite number in [-{MAX_WEIGHT:g}, {MAX_WEIGHT:g}], "
                             f"got {value!r}")
    return {name: float(weights.get(name, term.weight)) for name, term in TERMS.items()}


def terms(s: StepOutcome) -> dict[str, float]:
    """Every raw term of one step."""
    return {name: term.fn(s) for name, term in TERMS.items()}


def fill_steps(remaining: int, discount: float) -> float:
    """sum_{k=1..remaining} discount^k: the weight of the success fill."""
    if discount == 1.0:
        return float(remaining)
    return discount * (1.0 - discount ** remaining) / (1.0 - discount)


def dense_reward(raw: Mapping[str, float], weights: Mapping[str, float], remaining: int, fill_discount: float) -> float:
    """sum_k w_k term_k, plus on success the success fill: the most the other terms can pay in a step (every term
    lies in [0, 1], so the sum of their positive weights) for each of the `remaining` steps, the k-th weighted
    fill_discount^k. With fill_discount = the learner's gamma it pays what holding the object up to the horizon is
    worth to that learner, so only the success term rewards finishing sooner."""
    reward = 0.0
    for name, value in raw.items():
        reward += weights[name] * value
    if raw["success"]:
        per_step_max = 0.0
        for name, weight in weights.items():
            if name != "success":
                per_step_max += max(weight, 0.0)
        reward += per_step_max * fill_steps(remaining, fill_discount)
    return reward
