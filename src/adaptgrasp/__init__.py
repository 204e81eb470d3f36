"""adaptgrasp: environmentally-adaptive robotic grasping (MuJoCo), after "Towards Space-Based Environmentally-Adaptive
Robotic Grasping". Importing the package registers the Gymnasium tasks `adaptgrasp/GraspLift-v0` (the paper's) and
`adaptgrasp/GraspLiftSpace-v1` (Earth to near-microgravity, `sim.space`; -v0, its first version with softer jaws,
stays for the results measured on it)."""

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

for _id, _entry in (("adaptgrasp/GraspLiftSpace-v1", "make_env"), ("adaptgrasp/GraspLiftSpace-v0", "make_env_v0")):
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=f"adaptgrasp.sim.space:{_entry}", max_episode_steps=None)
