"""Scripted aware oracle under candidate drifts: knobs read at reset (stale) vs recomputed every step (per-step e)."""
import sys

import gymnasium as gym
import numpy as np

from adaptgrasp.evaluation.evaluate import drift_option, parse_drift
from adaptgrasp.sim.episodes import run_episode
from adaptgrasp.sim.scripted import Oracle, SpaceController


class PerStep(SpaceController):
    def act(self, env):
        if self._phase in ("close", "lift"):
            self._squeeze = self.knobs_for(env)[0]
        return super().act(env)

env = gym.make("adaptgrasp/GraspLiftSpace-v0", snapshot=False)
for item in sys.argv[1:]:
    d = parse_drift(item)
    res = {}
    for name, ctl in (("stale", SpaceController("adaptive")), ("per_step", PerStep("adaptive"))):
        s = [run_episode(env, Oracle(ctl), 7_000_000 + i, {"drift": drift_option(d, 7_000_000 + i, env.unwrapped.config.physics_ranges)})[0]["success"] for i in range(200)]
        res[name] = np.mean(s)
    print(item, res, flush=True)
