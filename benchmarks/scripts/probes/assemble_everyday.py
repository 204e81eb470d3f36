"""Assemble benchmarks/results/everyday_families_seed0.json (issue 54, seed 0) from the evaluations of
probes/everyday_evals.sh, the grammar fits' metrics and probes/iou_by_family.py's output."""
import json
import sys
from pathlib import Path

import numpy as np

from adaptgrasp.evaluation.robustness import load_eval, paired_difference
from adaptgrasp.sim.bench import machine

E = Path("outputs/evals_everyday")
OLD = Path("outputs/evals")
ORIGINAL = ("box", "cylinder", "ellipsoid", "capsule", "tri_prism", "morphed_cube", "superquadric", "hex_prism")
NEW = ("disc", "slab", "rod", "small", "blob")


def brief(folder: Path) -> dict:
    s = load_eval(folder)["summary"]
    out = {"episodes": s["episodes"], "success": s["success_rate"], "ci95": s["success_ci95"]}
    if "oracle_success_rate" in s:
        out["oracle_success"] = s["oracle_success_rate"]
        out["by_height"] = [{k: b[k] for k in ("bin", "episodes", "success", "oracle_success", "gap", "gap_ci95")}
                            for b in s["by_shape"]["height"]]
        out["by_width"] = [{k: b[k] for k in ("bin", "episodes", "success", "oracle_success", "gap", "gap_ci95")}
                           for b in s["by_shape"]["width"]]
        if len(s["by_shape"].get("family", [])) > 1:
            out["by_family"] = [{k: b[k] for k in ("bin", "episodes", "success", "oracle_success")}
                                for b in s["by_shape"]["family"]]
    out["skipped_meshes"] = len(s["skipped_meshes"])
    return out


def paired(a: Path, b: Path) -> dict:
    d = paired_difference([load_eval(a)], [load_eval(b)])
    return {"everyday_minus_default": round(d["difference"], 4), "ci95": [round(v, 4) for v in d["ci95"]],
            "pairs": d["pairs"]}


def oracle_gap(folder: Path) -> dict:
    """The policy minus the e-aware oracle on the same episodes (oracle.jsonl), paired."""
    e = load_eval(folder)
    oracle = {"folder": folder, "summary": e["summary"], "records": e["oracle"]}
    d = paired_difference([e], [oracle])
    return {"policy_minus_oracle": round(d["difference"], 4), "ci95": [round(v, 4) for v in d["ci95"]]}


def weighted(per: dict, n: dict, families) -> float:
    return round(sum(per[f] * n[f] for f in families) / sum(n[f] for f in families), 4)


def main() -> None:
    iou = json.loads(Path("outputs/iou_by_family.json").read_text())
    n = iou["samples_per_family"]
    grammar = {}
    for name, fit in (("everyday", "outputs/reproduce_everyday/grammar"), ("default", "outputs/reproduce_default/grammar")):
        grammar[name] = {ae: {"original_8_families": weighted(per, n, ORIGINAL), "new_5_families": weighted(per, n, NEW),
                              **{f: per[f] for f in NEW}}
                         for ae, per in iou[fit]["iou_by_family"].items()}
    ycb, flat, small = E / "everyday_ycb", E / "everyday_flat_thin", E / "everyday_small_irregular"
    result = {
        "what": "issue 54, seed 0: latent_env trained 300k steps on the everyday families (the 6 training families "
                "with disc, slab, rod, small and blob; grammar refit on them) beside the default-trained latent_env "
                "seed 0, on the same episodes; the e-aware scripted oracle paired where --oracle ran",
        "date": "2026-12-25", "machine": machine(),
        "commands": [
            ("adaptgrasp reproduce --preset everyday --variants latent_env --seeds 0   (grammar, then the run; the "
            "run itself trained with 1 torch thread beside another run)"),
            "bash benchmarks/scripts/probes/everyday_evals.sh",
            ("adaptgrasp eval COPY --out outputs/evals_everyday/everyday_on_default_held_out_seeds --objects "
            "held_out_seeds --episodes 1000   (COPY: the everyday run's final/ with its config's task.object_families "
            "emptied, so held_out_seeds draws the default's 6 families)"),
            ("python benchmarks/scripts/probes/iou_by_family.py outputs/reproduce_everyday/grammar "
            "outputs/reproduce_default/grammar"),
            "python benchmarks/scripts/probes/assemble_everyday.py",
        ],
        "grammar_held_out_iou": {"samples_per_family": n, **grammar},
        "training": json.loads(Path("outputs/reproduce_everyday/runs/latent_env_seed0/summary.json").read_text()),
        "training_report": {k: v["per_seed"][0] for k, v in next(iter(json.loads(Path(
            "outputs/reproduce_everyday/report/summary.json").read_text())["variants"].values())).items()
                            if isinstance(v, dict) and "per_seed" in v},
        "ycb": {"everyday": {**brief(ycb), **oracle_gap(ycb)},
                "default": {**brief(OLD / "ycb_500_pinch/latent_env_seed0"),
                            **oracle_gap(OLD / "ycb_500_pinch/latent_env_seed0")},
                "paired": paired(ycb, OLD / "ycb_500_pinch/latent_env_seed0")},
        "flat_thin": {"everyday": {**brief(flat), **oracle_gap(flat)},
                      "default": brief(OLD / "flat_thin_300/latent_env_seed0"),
                      "paired": paired(flat, OLD / "flat_thin_300/latent_env_seed0")},
        "small_irregular": {"everyday": {**brief(small), **oracle_gap(small)},
                            "default": brief(E / "default_small_irregular"),
                            "paired": paired(small, E / "default_small_irregular")},
    }
    # held_out_seeds draws unseen seeds of the run's own training families: for the default's 6 families the
    # everyday policy is evaluated through a copy of its run folder whose config names the task's default families.
    a, b = E / "everyday_on_default_held_out_seeds", E / "default_latent_env_seed0_held_out_seeds"
    result["held_out_seeds"] = {"everyday": brief(a), "default": brief(b), "paired": paired(a, b)}
    a, b = E / "everyday_held_out_families", E / "default_latent_env_seed0_held_out_families"
    result["held_out_families"] = {"everyday": brief(a), "default": brief(b), "paired": paired(a, b)}
    records = load_eval(E / "everyday_held_out_seeds")["records"]
    result["everyday_held_out_seeds_of_its_11_families"] = {
        "success": round(float(np.mean([r["success"] for r in records])), 4),
        "by_family": {f: round(float(np.mean([r["success"] for r in records if r["object_family"] == f])), 4)
                      for f in dict.fromkeys(r["object_family"] for r in records)},
        "note": "flat_thin and small_irregular evaluate seeds 0-199, which the everyday run trained on; these "
                "unseen seeds (10,000-10,199) are its held-out shapes of the new families"}
    y = result["ycb"]["everyday"]
    flat_bin = next(b for b in y["by_height"] if b["bin"] == "< 2 cm")
    result["targets_seed0"] = {
        "ycb_within_5_points_of_oracle": y["policy_minus_oracle"] >= -0.05,
        "ycb_at_least_0.90": y["success"] >= 0.90,
        "ycb_flat_within_10_points": flat_bin["gap"] <= 0.10,
        "held_out_seeds_drop_at_most_1_point": result["held_out_seeds"]["paired"]["everyday_minus_default"] >= -0.01,
        "held_out_families_drop_at_most_1_point":
            result["held_out_families"]["paired"]["everyday_minus_default"] >= -0.01,
    }
    out = Path("benchmarks/results/everyday_families_seed0.json")
    out.write_text(json.dumps(result, indent=1) + "\n")
    json.dump(result["targets_seed0"], sys.stdout)


if __name__ == "__main__":
    main()
