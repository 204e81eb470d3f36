"""Assemble benchmarks/results/space_adaptation_seed0.json from the seed-0 runs and evaluations."""
# The latent_hist run has since moved to outputs/reproduce_space/runs/latent_hist_seed0 (its phase-2 fits inside).
import json
import subprocess
import sys
from pathlib import Path

from adaptgrasp.evaluation.robustness import load_eval, paired_difference
from adaptgrasp.sim.bench import machine

E = Path("outputs/space_h30/evals")
R = Path("outputs/reproduce_space/runs")
H = Path("outputs/adapt/latent_hist_seed0")
evals = {p.name: p for p in sorted(E.iterdir()) if (p / "summary.json").exists()}
# The default phase 2 (1,000 episodes x 4 iterations, 10 epochs) is the estimate; the first fit (250 x 4, 40
# epochs), which memorized its episodes, is kept as *_first_fit.
M = Path("outputs/space_h30/evals_more")
for name in ("latent_hist_estimated", "drift_estimated"):
    if name in evals:
        evals[name + "_first_fit"] = evals.pop(name)
    if (M / name / "summary.json").exists():
        evals[name] = M / name
out = {"task": "adaptgrasp/GraspLiftSpace-v0 (30-step budget, aware oracle closing at full speed)", "seed": 0,
       "commands": [
           "adaptgrasp reproduce --preset space --variants latent_env latent --seeds 0 --parallel 2",
           "adaptgrasp train --variant latent_hist --task.id adaptgrasp/GraspLiftSpace-v0 --reward.lift-speed 0 "
           "--grammar outputs/reproduce_space/grammar --out outputs/adapt/latent_hist_seed0 --threads 1 (beside them; "
           "the space preset's settings)",
           "adaptgrasp adapt outputs/adapt/latent_hist_seed0 --episodes 250 --epochs 40 (the first fit; the defaults then)",
           "adaptgrasp adapt COPY_OF_THE_RUN (today's defaults: --episodes 1000 --epochs 10)",
           "adaptgrasp eval RUN --out DIR --episodes 1000 [--oracle] [--e-mode estimated|true|stale|zero|reset] "
           "[--drift gravity_z=-9.81@8]",
           "python benchmarks/scripts/gap_recovered.py ...; python benchmarks/scripts/context_gain.py ..."],
       "grammar": "outputs/reproduce_space/grammar: the space grammar fit of the previous session (e ranges unchanged)",
       "machine": machine(), "evaluations": {}}
for name, folder in evals.items():
    s = json.loads((folder / "summary.json").read_text())
    row = {"variant": s["variant"], "policy_step": s["policy_step"], "e_mode": s["spec"]["e_mode"],
           "drift": s["spec"].get("drift", ""), "episodes": s["episodes"],
           "success": round(s["success_rate"], 4), "ci95": [round(v, 4) for v in s["success_ci95"]],
           "outcomes": {k: round(v, 4) for k, v in s["cells"][0]["outcome_rates"].items()}}
    if "oracle_success_rate" in s:
        row["oracle_success"] = round(s["oracle_success_rate"], 4)
    out["evaluations"][name] = row

def pair(a, b):
    if a in evals and b in evals:
        d = paired_difference([load_eval(evals[a])], [load_eval(evals[b])])
        return {k: (round(v, 4) if isinstance(v, float) else [round(x, 4) for x in v] if isinstance(v, list) else v)
                for k, v in d.items()}

def script(name, *args):
    return json.loads(subprocess.run([sys.executable, f"benchmarks/scripts/{name}", *map(str, args)], check=True,
                                     capture_output=True, text=True).stdout)

out["paired"] = {k: v for k, v in {
    "latent_env - latent": pair("latent_env", "latent"),
    "latent_hist(true e) - latent": pair("latent_hist_true", "latent"),
    "latent_hist(estimated) - latent": pair("latent_hist_estimated", "latent"),
    "latent_hist(true e) - latent_hist(estimated)": pair("latent_hist_true", "latent_hist_estimated"),
    "latent_env - latent_env(another episode's e)": pair("latent_env", "latent_env_stale"),
    "latent_hist(estimated) - latent_hist(e = 0)": pair("latent_hist_estimated", "latent_hist_zero"),
    "drift: per-step e - e read at reset": pair("drift_true", "drift_reset"),
    "drift: estimated - e read at reset": pair("drift_estimated", "drift_reset"),
    "latent_hist(estimated, first fit) - latent_hist(e = 0)": pair("latent_hist_estimated_first_fit", "latent_hist_zero"),
}.items() if v is not None}
if all(k in evals for k in ("latent_hist_estimated", "latent", "latent_env")):
    g = script("gap_recovered.py", "--hist", evals["latent_hist_estimated"], "--blind", evals["latent"],
               "--privileged", evals["latent_env"])
    g.pop("machine"); out["gap_recovered"] = g["gap_recovered"]; out["gap_recovered_ci"] = g["gap_recovered_ci"]
    out["gap_recovered_detail"] = g
    if "latent_hist_true" in evals:
        g2 = script("gap_recovered.py", "--hist", evals["latent_hist_estimated"], "--blind", evals["latent"],
                    "--privileged", evals["latent_hist_true"])
        g2.pop("machine"); out["gap_recovered_against_its_own_privileged_policy"] = g2
if all(k in evals for k in ("drift_estimated", "drift_reset", "drift_true")):
    g = script("gap_recovered.py", "--hist", evals["drift_estimated"], "--blind", evals["drift_reset"],
               "--privileged", evals["drift_true"])
    g.pop("machine"); out["drift"] = {"axis": "gravity_z=-9.81@8 (gravity steps to Earth's at step 8)", **g}
adapt = Path("outputs/adapt/latent_hist_seed0_more/adaptation/adapt.json")
first = json.loads((H / "adaptation" / "adapt.json").read_text())
out["adaptation_first_fit"] = {"config": first["config"], "iterations": first["iterations"],
                               "success_on_estimate": first["validation"]["success_on_estimate"],
                               "final_error": first["validation"]["final_error"]}
if adapt.exists():
    a = json.loads(adapt.read_text())
    curve = a["validation"]["error_by_step"]
    at = [0, 5, 10, 15, 20, 25, curve["step"][-1]]
    out["adaptation"] = {"config": a["config"], "iterations": a["iterations"], "success_on_estimate": a["validation"]["success_on_estimate"],
                         "error_by_step": {n: {str(t): curve[n][curve["step"].index(t)] for t in at if t in curve["step"]}
                                           for n in curve if n not in ("step", "episodes")},
                         "episodes_reaching_step": {str(t): curve["episodes"][curve["step"].index(t)] for t in at if t in curve["step"]}}
for run in (R / "latent_env_seed0", R / "latent_seed0", H):
    if (run / "eval.csv").exists():
        rows = (run / "eval.csv").read_text().splitlines()[1:]
        out.setdefault("periodic_evaluation", {})[run.name] = [r.split(",")[:2] for r in rows]
Path("benchmarks/results/space_adaptation_seed0.json").write_text(json.dumps(out, indent=1))
print(json.dumps({k: out[k] for k in out if k not in ("machine", "commands", "periodic_evaluation")}, indent=1)[:6000])
