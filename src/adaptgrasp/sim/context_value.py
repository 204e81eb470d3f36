"""The value of context: what knowing e is worth to a task's scripted controller family (`adaptgrasp bench context`).

On the same fixed, seeded episodes of the task's training distribution:
- `aware`: the family's e-aware oracle (its e-dependent knobs read from e);
- `blind`: the same controller with its knobs fixed at the one setting that is best over the training distribution,
  found by a grid search on separate search episodes (reported), so the evaluation episodes do not choose it;
- `reactive`: e-blind, but using what it senses during the episode (slip), the ceiling of adapting from history.
value_of_context = success(aware) - success(blind), with a bootstrap 95 % interval over the paired episodes. Also:
the value of each entry of e (the aware oracle told 0, its range's middle, for that entry alone), and a table over a
grid of gravity x mu_obj x mass_scale (each cell's physics forced at the low, middle and high end of the task's
ranges).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from adaptgrasp.metrics import bootstrap_ci
from adaptgrasp.sim import physics as phys
from adaptgrasp.sim.episodes import run_episode
from adaptgrasp.sim.scripted import (
    SPACE_GRID,
    SPACE_KNOBS,
    Oracle,
    ScriptedController,
    ScriptedSettings,
    SpaceController,
)
from adaptgrasp.sim.space import TASK_ID as SPACE_TASK_ID

CONTEXT_SEED = 7_000_000
"""Evaluation episodes use seeds CONTEXT_SEED + i, search episodes CONTEXT_SEED + 500,000 + i: disjoint from
training (seed * 1000 + ...), evaluation (1,000,000 and 5,000,000 + i) and oracle (2,000,000 + ...) seeds."""
SEARCH_OFFSET = 500_000
GRID_PARAMETERS = ("gravity_z", "mu_obj", "mass_scale")


@dataclass(frozen=True)
class ControlFamily:
    """A task's scripted controllers: the e-aware one, the blind one at a knob setting, and the reactive one."""

    knobs: tuple[str, ...]
    """The e-dependent knobs a blind controller must fix (named in the output)."""
    grid: tuple[tuple[float, ...], ...]
    """The knob settings the blind search tries, one value per knob each."""
    aware: Callable[[tuple[str, ...]], ScriptedController]
    """The aware controller, told e except for the given entries (read as 0)."""
    blind: Callable[..., ScriptedController]
    """The blind controller at one setting (its values as arguments, in knobs order)."""
    reactive: Callable[[], ScriptedController]


FAMILIES: dict[str, ControlFamily] = {
    "adaptgrasp/GraspLift-v0": ControlFamily(
        knobs=("lift_speed",), grid=tuple((v,) for v in (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)),
        aware=lambda blind_entries=(): ScriptedController("adaptive", blind_entries=blind_entries),
        blind=lambda value: ScriptedController("fixed", ScriptedSettings(lift_speed=value)),
        reactive=lambda: ScriptedController("reactive")),
    SPACE_TASK_ID: ControlFamily(
        knobs=SPACE_KNOBS, grid=SPACE_GRID,
        aware=lambda blind_entries=(): SpaceController("adaptive", blind_entries=blind_entries),
        blind=lambda squeeze, lift, close: SpaceController(
            "fixed", ScriptedSettings(squeeze=squeeze, lift_speed=lift, close_speed=close)),
        reactive=lambda: SpaceController("reactive")),
}
"""The control family of each task id."""


def _successes(env, controller: ScriptedController, seeds, options=None) -> np.ndarray:
    oracle = Oracle(controller)
    return np.array([run_episode(env, oracle, seed, options)[0]["success"] for seed in seeds], dtype=float)


def _rate(values: np.ndarray) -> dict:
    low, high = bootstrap_ci(values)
    return {"success": round(float(values.mean()), 4), "ci95": [round(low, 4), round(high, 4)]}


def _grid_values(ranges: phys.PhysicsRanges, name: str) -> list[float]:
    low, high = ranges.bounds[name]
    if ranges.transform.get(name) == "log":  # the middle on the scale e is normalized on
        middle = float(np.sign(low) * np.sqrt(low * high))
    else:
        middle = (low + high) / 2.0
    return [float(low), middle, float(high)]


def value_of_context(task_id: str = "adaptgrasp/GraspLift-v0", episodes: int = 1000, search_episodes: int = 300,
                     grid_episodes: int = 30, seed: int = CONTEXT_SEED, progress: bool = True) -> dict:
    """The value-of-context benchmark of one task (see the module docstring); a JSON-ready dict."""
    import gymnasium as gym
    from tqdm import tqdm

    if task_id not in FAMILIES:
        raise ValueError(f"task must be one of {sorted(FAMILIES)} (a task with a scripted control family), "
                         f"got {task_id!r}")
    for name, value, low in (("episodes", episodes, 2), ("search_episodes", search_episodes, 1),
                             ("grid_episodes", grid_episodes, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    family = FAMILIES[task_id]
    env = gym.make(task_id, snapshot=False)
    base = env.unwrapped
    evaluation = range(seed, seed + episodes)
    search = range(seed + SEARCH_OFFSET, seed + SEARCH_OFFSET + search_episodes)
    steps = len(family.grid) + 2 + len(base.context_names) + 1
    bar = tqdm(total=steps, disable=not progress, desc=f"value of context [{task_id}]", unit="arm")
    try:
        searched = {}
        for setting in family.grid:
            searched[setting] = float(_successes(env, family.blind(*setting), search).mean())
            bar.update()
        best = max(family.grid, key=lambda v: (searched[v], v))  # ties: the larger (faster) setting
        aware = _successes(env, family.aware(()), evaluation)
        blind = _successes(env, family.blind(*best), evaluation)
        bar.update()
        reactive = _successes(env, family.reactive(), evaluation)
        bar.update()
        per_parameter = {}
        for name in base.context_names:
            told_all_but = _successes(env, family.aware((name,)), evaluation)
            difference = aware - told_all_but
            low, high = bootstrap_ci(difference)
            per_parameter[name] = {"success_without_it": round(float(told_all_but.mean()), 4),
                                   "value": round(float(difference.mean()), 4), "ci95": [round(low, 4), round(high, 4)]}
            bar.update()
        ranges = base.config.physics_ranges
        cells = []
        grid_seeds = range(seed, seed + grid_episodes)
        for values in itertools.product(*(_grid_values(ranges, n) for n in GRID_PARAMETERS)):
            forced = {"physics": dict(zip(GRID_PARAMETERS, values))}
            a, b, r = (_successes(env, c, grid_seeds, forced).mean() for c in
                       (family.aware(()), family.blind(*best), family.reactive()))
            cells.append({**forced["physics"], "aware": round(float(a), 4), "blind": round(float(b), 4),
                          "reactive": round(float(r), 4)})
        bar.update()
    finally:
        bar.close()
        env.close()
    value = aware - blind
    low, high = bootstrap_ci(value)
    recovered = reactive - blind
    return {
        "task": task_id, "episodes": episodes, "search_episodes": search_episodes, "grid_episodes": grid_episodes,
        "seed": seed,
        "value_of_context": round(float(value.mean()), 4), "value_of_context_ci": [round(low, 4), round(high, 4)],
        "aware_success": round(float(aware.mean()), 4), "blind_success": round(float(blind.mean()), 4),
        "blind_setting": dict(zip(family.knobs, best)),
        "blind_search": {",".join(map(str, k)): round(v, 4) for k, v in searched.items()},
        "reactive_success": round(float(reactive.mean()), 4),
        "reactive_recovers": round(float(recovered.mean() / value.mean()), 4) if value.mean() > 0 else None,
        "aware": _rate(aware), "blind": _rate(blind), "reactive": _rate(reactive),
        "per_parameter_value": per_parameter,
        "grid_parameters": list(GRID_PARAMETERS), "cells": cells,
        "aware_min_cell": min(c["aware"] for c in cells),
    }
