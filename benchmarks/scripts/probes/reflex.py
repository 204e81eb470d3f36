"""Aware oracle with and without a slip reflex capped at the crushing ceiling, on the low cells (h30)."""
import collections
import json

import gymnasium as gym

from adaptgrasp.sim import scripted
from adaptgrasp.sim.scripted import CRUSH_MARGIN, SpaceController, run_episodes


class Reflex(SpaceController):
    def reset(self, env):
        super().reset(env)
        self._cap = self._told(env).crushing_force / CRUSH_MARGIN
    def act(self, env):
        if self._phase == "lift":
            obj, tcp = env.data.xpos[env.handles.target_body], env.data.qpos[env._arm_slice][:3]
            if self._heights is not None:
                rise = float(tcp[2]) - self._heights[1]
                if rise > 1e-4 and float(obj[2]) - self._heights[0] < scripted.REACTIVE_LAG * rise:
                    self._squeeze = max(self._squeeze, min(self._squeeze * 2.0, self._cap))
            self._heights = (float(obj[2]), float(tcp[2]))
        return super().act(env)

cells = json.load(open("benchmarks/results/context_value_space.json"))["cells"]
low = [c for c in cells if c["aware"] < 0.9]
env = gym.make("adaptgrasp/GraspLiftSpace-v0", snapshot=False)
for c in low:
    forced = {k: c[k] for k in ("gravity_z", "mu_obj", "mass_scale")}
    out = []
    for ctl in (SpaceController("adaptive"), Reflex("adaptive")):
        recs = run_episodes(env, ctl, 40, 7_000_000, {"physics": forced})
        out.append((sum(r["success"] for r in recs) / 40, dict(collections.Counter(r["failure"] for r in recs))))
    print({k: round(v, 3) for k, v in forced.items()}, out, flush=True)
