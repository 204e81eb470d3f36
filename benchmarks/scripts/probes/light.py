"""Aware oracle on light targets (mass 0.2) at horizon 30: outcomes by closing speed."""
import collections
import sys

import gymnasium as gym

from adaptgrasp.sim import scripted, space
from adaptgrasp.sim.scripted import SpaceController, run_episodes

# (the task horizon is 30 since 47a3f46; this probe ran before that change with the horizon patched to 30)
env = gym.make(space.TASK_ID, snapshot=False)
for close in map(float, sys.argv[1:]):
    scripted.SPACE_CLOSE_SPEED = close
    for g in (-9.81, -0.1):
        recs = run_episodes(env, SpaceController("adaptive"), 40, 7_000_000, {"physics": {"mass_scale": 0.2, "gravity_z": g}})
        print(close, g, sum(r["success"] for r in recs) / len(recs), collections.Counter(r["failure"] for r in recs), flush=True)
