"""GraspLiftSpace-v1: the grasp-and-lift task from Earth to near-microgravity, where the context decides the grasp.

Everything of GraspLift-v0 holds (`sim.task`) except what follows.

Context (e, 9 entries)
    The paper's 8 over wider ranges, then one more (`physics.SPACE_RANGES`): gravity_z -9.81 .. -0.1 m/s^2 (Earth,
    Mars -3.71, the Moon -1.62, small bodies), mass_scale 0.2 .. 5 and crush_strength 5 .. 15 N, these three drawn
    and normalized on a log scale; mu_obj 0.05 .. 1.2, mu_table 0.05 .. 1.0, mu_gripper 0.5 .. 1.0, restitution
    0 .. 0.4 (below `physics.MAX_RESTITUTION`, the most MuJoCo's contacts reproduce), damping 0 .. 0.4 1/s. Every
    target weighs 0.1 kg at mass_scale 1 (`TaskConfig.target_mass`), so mass_scale tells the mass (0.02 .. 0.5 kg).

Mechanisms (each physical, none reads e; chosen by measurement: `benchmarks/results/context_value_space.json`)
    - A force-controlled gripper: the action's last entry is the squeeze, each jaw's force limit, 0.3 .. 30 N on a
      log scale (`TaskConfig.squeeze_action`). A two-pad hold needs 2 mu_pair F >= m (|g| + a): the squeeze that
      holds grows with weight and lift acceleration over the pads' friction with the target. The jaw servos are
      stiff (5,000 N/m, `TaskConfig.jaw_stiffness`), so the squeeze commanded is the squeeze delivered on any target
      1.2 cm wide or more; GraspLift-v0's 500 N/m press with at most ~250 N/m x the target's width (10 N on 4 cm).
    - Fragile targets: a finger pressing on the target harder than its crushing force, averaged over a control step
      (50 ms, the mean of 100 Hz samples), breaks it (`crushed`). A first contact knocks for 2-6 ms at up to ~2.5x
      the squeeze; that spike is the soft contact's penetration recovery, set by its solver parameters, and judging
      crushing by it capped the aware oracle at 0.60-0.70 on light targets whatever it squeezed (0.88 judged on the
      step's mean). The crushing force is crush_strength x mass_scale: at a fixed geometry, the strength of a porous
      or cellular material grows with its density (linearly for prismatic cells crushed along their axis, Gibson &
      Ashby, Cellular Solids, 1997). A light target is held only inside a narrow band of
      squeeze and a heavy one at high gravity needs a squeeze that crushes a light one, so no single squeeze serves
      the distribution. (With a crushing force independent of the mass, a blind squeeze matches an aware one wherever
      every context stays solvable: `benchmarks/results/squeeze_window_bound.json`.)
    - A time budget: the horizon is 30 control steps (1.5 s, a capture window), which a full-speed lift meets and a
      slow one, whose gentler onset would lower the hold the squeeze must give, mostly does not. At 36 steps a blind
      lift at 0.3 of full speed still finished (0.807 of 300 episodes at 2 N) and the value of context was 0.136; at
      30 it falls to 0.243 and the value to 0.196 (`benchmarks/results/context_value_space.json`, docs/space.md).
    - Floating away: a target that the gripper touched, not held, and that moved 5 cm from where it rested ends the
      episode (`floated_away`): at low gravity on a slippery table a push is not stopped by friction.

Success is GraspLift-v0's, the same in every gravity: held by both pads and carried >= 8 cm above its rest pose for
3 steps.

GraspLiftSpace-v0 (`TASK_ID_V0`) is this task with GraspLift-v0's 500 N/m jaws, kept so that the results measured
on it reproduce. Its jaws did not deliver a squeeze above ~10 N on most targets: the heavy, slippery Earth corner
(mass_scale 5, mu_obj 0.05) capped every squeeze from 17 to 30 N at 0.60 of episodes, the pads pressing 4-12 N at the
lift; with stiff jaws the aware oracle holds 0.95 of the same episodes (docs/space.md).
"""

from __future__ import annotations

from adaptgrasp.sim import physics as phys
from adaptgrasp.sim.config import TaskConfig

TASK_ID = "adaptgrasp/GraspLiftSpace-v1"
TASK_ID_V0 = "adaptgrasp/GraspLiftSpace-v0"
JAW_STIFFNESS = 5000.0
"""The jaw servos' position gain (N/m): 30 N, the squeeze range's top, from 6 mm of travel left (a 1.2 cm target)."""
TARGET_MASS = 0.1
"""Nominal mass (kg) of every target of the space family."""
FLOAT_AWAY = 0.05
"""Distance (m) from its rest position at which a touched, unheld target has floated away."""
HORIZON = 30
"""Control steps per episode (1.5 s): the time budget of the module docstring."""

SPACE_TASK = TaskConfig(
    physics_ranges=phys.SPACE_RANGES,
    normalization_ranges=phys.SPACE_RANGES,
    squeeze_action=True,
    target_mass=TARGET_MASS,
    float_away=FLOAT_AWAY,
    horizon=HORIZON,
    jaw_stiffness=JAW_STIFFNESS,
)
"""The space family's task: GraspLift-v0's defaults with the ranges and mechanisms of the module docstring."""
SPACE_TASK_V0 = SPACE_TASK.replace(jaw_stiffness=TaskConfig().jaw_stiffness)
"""GraspLiftSpace-v0: SPACE_TASK with GraspLift-v0's jaws (the module docstring's last paragraph)."""


def make_env(config: TaskConfig | None = None, render_mode: str | None = None, **overrides):
    """The space family's env (the Gymnasium entry point): SPACE_TASK with any TaskConfig overrides."""
    from adaptgrasp.sim.task import GraspLiftEnv

    return GraspLiftEnv(config or SPACE_TASK, render_mode=render_mode, **overrides)


def make_env_v0(config: TaskConfig | None = None, render_mode: str | None = None, **overrides):
    """GraspLiftSpace-v0's env: SPACE_TASK_V0 with any TaskConfig overrides."""
    return make_env(config or SPACE_TASK_V0, render_mode=render_mode, **overrides)
