"""adaptgrasp: environmentally-adaptive robotic grasping (MuJoCo), after "Towards Space-Based Environmentally-Adaptive
Robotic Grasping". Importing the package registers the Gymnasium tasks `adaptgrasp/GraspLift-v0` (the paper's) and
`adaptgrasp/GraspLiftSpace-v0` (Earth to near-microgravity, `sim.space`)."""

import os

# Offscreen rendering on the CPU (Mesa llvmpipe through EGL); must be chosen before mujoco is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium  # noqa: E402

__version__ = "0.1.0"

if "adaptgrasp/GraspLift-v0" not in gymnasium.registry:
    gymnasium.register(
        id="adaptgrasp/GraspLift-v0",
        entry_point="adaptgrasp.sim.task:GraspLiftEnv",
        max_episode_steps=None,  # the task truncates itself at TaskConfig.horizon
    )

if "adaptgrasp/GraspLiftSpace-v0" not in gymnasium.registry:
    gymnasium.register(
        id="adaptgrasp/GraspLiftSpace-v0",
        entry_point="adaptgrasp.sim.space:make_env",
        max_episode_steps=None,
    )
