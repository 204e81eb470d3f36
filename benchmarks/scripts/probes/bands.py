"""Is every context of the low cells solvable by this control family? For each episode of each cell of
`context_value_space.json` whose aware oracle is under 0.90, every squeeze of a ladder (full-speed lift and closing,
the aware oracle's speeds): an episode is solvable when some squeeze succeeds. Same episodes as probes/reflex.py."""
import collections
import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

from adaptgrasp.sim.scripted import ScriptedSettings, SpaceController, run_episodes

LADDER = tuple(float(s) for s in np.geomspace(0.3, 30.0, 17).round(2))
episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 40
cells = json.loads(Path("benchmarks/results/context_value_space.json").read_text())["cells"]
env = gym.make("adaptgrasp/GraspLiftSpace-v0", snapshot=False)
for c in (c for c in cells if c["aware"] < 0.9):
    forced = {k: c[k] for k in ("gravity_z", "mu_obj", "mass_scale")}
    aware = run_episodes(env, SpaceController("adaptive"), episodes, 7_000_000, {"physics": forced})
    wins = np.array([[r["success"] for r in run_episodes(
        env, SpaceController("fixed", ScriptedSettings(squeeze=s, close_speed=1.0)), episodes, 7_000_000,
        {"physics": forced})] for s in LADDER])
    solvable = wins.any(axis=0)
    print(json.dumps({"cell": {k: round(v, 3) for k, v in forced.items()},
                      "aware": round(float(np.mean([r["success"] for r in aware])), 3),
                      "aware_failures": dict(collections.Counter(r["failure"] for r in aware if not r["success"])),
                      "some_squeeze": round(float(solvable.mean()), 3),
                      "best_single": [LADDER[int(wins.mean(1).argmax())], round(float(wins.mean(1).max()), 3)],
                      "per_squeeze": dict(zip(map(str, LADDER), wins.mean(1).round(3).tolist()))}), flush=True)
