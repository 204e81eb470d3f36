"""The registered tasks by Gymnasium id, as the TaskConfig each one's `gym.make` gives (what `--task` accepts)."""

from __future__ import annotations

from adaptgrasp.sim.config import TaskConfig
from adaptgrasp.sim.space import SPACE_TASK, SPACE_TASK_V0, TASK_ID_V0
from adaptgrasp.sim.space import TASK_ID as SPACE

GRASPLIFT = "adaptgrasp/GraspLift-v0"
TASK_IDS = (GRASPLIFT, SPACE, TASK_ID_V0)
"""GraspLiftSpace-v0 last: superseded by -v1 (stiffer jaws), kept so that runs and results made on it reproduce."""


def task_config(task_id: str, field: str = "task") -> TaskConfig:
    """The TaskConfig of a registered task; `field` names the option in the error for an unknown id."""
    if task_id == GRASPLIFT:
        return TaskConfig()
    if task_id == SPACE:
        return SPACE_TASK
    if task_id == TASK_ID_V0:
        return SPACE_TASK_V0
    raise ValueError(f"{field} must be one of {list(TASK_IDS)}, got {task_id!r}")
