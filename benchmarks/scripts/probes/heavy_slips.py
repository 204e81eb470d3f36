"""Why does the heavy, slippery Earth corner slip at every squeeze? (issue 52; docs/space.md, GraspLiftSpace-v1)

On the 40 episodes of bands.py's heavy cell (mass scale 5, mu_obj 0.05, g = -9.81) at a fixed 22.5 N squeeze: the
pads' contact-normal tilt from horizontal at the first step both pads press (a tilt past the friction cone would
squeeze the target out whatever the force), and the pad force the target feels over the close and the lift (the
larger pad's normal force, summed over its contacts), against the success of each episode. JSON on stdout.

    python benchmarks/scripts/probes/heavy_slips.py [TASK_ID]     (default adaptgrasp/GraspLiftSpace-v0)
"""
import json
import math
import sys

import gymnasium as gym
import mujoco
import numpy as np

from adaptgrasp.sim.scripted import Oracle, ScriptedSettings, SpaceController

SQUEEZE = 22.5
CELL = {"gravity_z": -9.81, "mu_obj": 0.05, "mass_scale": 5.0}


def main() -> None:
    task = sys.argv[1] if len(sys.argv) > 1 else "adaptgrasp/GraspLiftSpace-v0"
    env = gym.make(task, snapshot=False)
    oracle = Oracle(SpaceController("fixed", ScriptedSettings(squeeze=SQUEEZE, close_speed=1.0)))
    rows = []
    for i in range(40):
        obs, info = env.reset(seed=7_000_000 + i, options={"physics": CELL})
        u = env.unwrapped
        oracle.start(env)
        h, pads, wrench = u.handles, {int(g) for g in u.handles.finger_geoms}, np.zeros(6)
        tilt, forces, done = None, [], False
        while not done:
            obs, _, terminated, truncated, info = env.step(oracle.act(obs))
            done = terminated or truncated
            if oracle.controller._phase in ("close", "lift"):
                forces.append(u._target_contacts()[0])
            if tilt is None and all(u._pads_touching()):
                angles = []
                for k in range(u.data.ncon):
                    geoms = {int(g) for g in u.data.contact.geom[k]}
                    mujoco.mj_contactForce(u.model, u.data, k, wrench)
                    if h.target_geom in geoms and geoms & pads and wrench[0] > 0.5:
                        angles.append(math.degrees(math.asin(min(1.0, abs(u.data.contact.frame[k][2])))))
                tilt = max(angles) if angles else None
        mu_pair = (CELL["mu_obj"] + u.params.mu_gripper) / 2.0
        pressed = float(np.median(forces)) if forces else 0.0
        weight = u.model.body_mass[h.target_body] * abs(CELL["gravity_z"])
        rows.append({"success": bool(info["success"]), "normal_tilt_deg": tilt, "pad_force": pressed,
                     "hold_ratio": 2.0 * mu_pair * pressed / weight,
                     "cone_deg": math.degrees(math.atan(mu_pair))})
    out = {"task": task, "cell": CELL, "squeeze": SQUEEZE, "episodes": len(rows)}
    for name, keep in (("successes", True), ("failures", False)):
        part = [r for r in rows if r["success"] == keep]
        out[name] = {"episodes": len(part), **{
            f"{k}_median": round(float(np.median([r[k] for r in part if r[k] is not None])), 3)
            for k in ("normal_tilt_deg", "pad_force", "hold_ratio", "cone_deg")}} if part else {"episodes": 0}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
