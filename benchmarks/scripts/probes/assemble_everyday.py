"""Assemble issue 54's result file from the evaluations of probes/everyday_evals.sh (one folder per seed), the
grammar fits' metrics and probes/iou_by_family.py's output.

    python benchmarks/scripts/probes/assemble_everyday.py --seeds 0 1 2      -> everyday_families.json (per seed,
                                                                               and the seeds pooled per episode)

everyday_families_seed0.json was written by this script's seed-0 version (commit 00bfacf); `--seeds 0` gives the
same figures in this layout.
"""
import argparse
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


def seed_block(s: int, report: dict) -> dict:
    """One seed's figures: its everyday-trained policy beside the default-trained one of the same seed."""
    e = E / f"seed{s}"
    old_ycb, old_flat = OLD / f"ycb_500_pinch/latent_env_seed{s}", OLD / f"flat_thin_300/latent_env_seed{s}"
    block = {
        "training": json.loads(Path(f"outputs/reproduce_everyday/runs/latent_env_seed{s}/summary.json").read_text()),
        "training_report": {k: v for k, v in next(r for r in report["runs"] if r["seed"] == s).items()
                            if k not in ("variant", "seed", "run")},
        "ycb": {"everyday": {**brief(e / "ycb"), **oracle_gap(e / "ycb")},
                "default": {**brief(old_ycb), **oracle_gap(old_ycb)},
                "paired": paired(e / "ycb", old_ycb)},
        "flat_thin": {"everyday": {**brief(e / "flat_thin"), **oracle_gap(e / "flat_thin")},
                      "default": brief(old_flat), "paired": paired(e / "flat_thin", old_flat)},
        "small_irregular": {"everyday": {**brief(e / "small_irregular"), **oracle_gap(e / "small_irregular")},
                            "default": brief(e / "default_small_irregular"),
                            "paired": paired(e / "small_irregular", e / "default_small_irregular")},
    }
    a, b = e / "on_default_held_out_seeds", e / "default_held_out_seeds"
    block["held_out_seeds"] = {"everyday": brief(a), "default": brief(b), "paired": paired(a, b)}
    a, b = e / "held_out_families", e / "default_held_out_families"
    block["held_out_families"] = {"everyday": brief(a), "default": brief(b), "paired": paired(a, b)}
    records = load_eval(e / "held_out_seeds")["records"]
    block["everyday_held_out_seeds_of_its_11_families"] = {
        "success": round(float(np.mean([r["success"] for r in records])), 4),
        "by_family": {f: round(float(np.mean([r["success"] for r in records if r["object_family"] == f])), 4)
                      for f in dict.fromkeys(r["object_family"] for r in records)},
        "note": "flat_thin and small_irregular evaluate seeds 0-199, which the everyday run trained on; these "
                "unseen seeds (10,000-10,199) are its held-out shapes of the new families"}
    return block


def pooled(seeds) -> dict:
    """The seeds pooled per episode (each episode's success averaged over seeds), paired with the oracle and with
    the default-trained seeds on the same episodes; the flat and the thin bins the same way."""
    ycb = [load_eval(E / f"seed{s}" / "ycb") for s in seeds]
    default = [load_eval(OLD / f"ycb_500_pinch/latent_env_seed{s}") for s in seeds]
    oracle = [{"records": ycb[0]["oracle"]}]

    def subset(evals, keep):
        return [{**x, "records": [r for r in x["records"] if keep(r)]} for x in evals]

    out = {}
    for name, keep in (("all", lambda r: True), ("< 2 cm tall", lambda r: r["object_extents"][2] < 0.02),
                       ("< 2 cm wide", lambda r: min(r["object_extents"][:2]) < 0.02)):
        a, o, d = subset(ycb, keep), subset(oracle, keep), subset(default, keep)
        vs_oracle, vs_default = paired_difference(a, o), paired_difference(a, d)
        out[name] = {"episodes": vs_oracle["pairs"], "everyday": round(vs_oracle["a_success"], 4),
                     "oracle": round(vs_oracle["b_success"], 4), "default": round(vs_default["b_success"], 4),
                     "everyday_minus_oracle": round(vs_oracle["difference"], 4),
                     "everyday_minus_oracle_ci95": [round(v, 4) for v in vs_oracle["ci95"]],
                     "everyday_minus_default": round(vs_default["difference"], 4),
                     "everyday_minus_default_ci95": [round(v, 4) for v in vs_default["ci95"]]}
    out["per_seed_success"] = [round(float(np.mean([r["success"] for r in x["records"]])), 4) for x in ycb]
    for name, a_dir, b_dir in (("held_out_seeds", "on_default_held_out_seeds", "default_held_out_seeds"),
                               ("held_out_families", "held_out_families", "default_held_out_families")):
        d = paired_difference([load_eval(E / f"seed{s}" / a_dir) for s in seeds],
                              [load_eval(E / f"seed{s}" / b_dir) for s in seeds])
        out[name] = {"everyday": round(d["a_success"], 4), "default": round(d["b_success"], 4),
                     "everyday_minus_default": round(d["difference"], 4), "ci95": [round(v, 4) for v in d["ci95"]]}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    seeds = parser.parse_args().seeds
    iou = json.loads(Path("outputs/iou_by_family.json").read_text())
    n = iou["samples_per_family"]
    grammar = {}
    for name, fit in (("everyday", "outputs/reproduce_everyday/grammar"), ("default", "outputs/reproduce_default/grammar")):
        grammar[name] = {ae: {"original_8_families": weighted(per, n, ORIGINAL), "new_5_families": weighted(per, n, NEW),
                              **{f: per[f] for f in NEW}}
                         for ae, per in iou[fit]["iou_by_family"].items()}
    report = json.loads(Path("outputs/reproduce_everyday/report/summary.json").read_text())
    seeds_text = " ".join(map(str, seeds))
    result = {
        "what": f"issue 54, seeds {seeds_text}: latent_env trained 300k steps on the everyday families (the 6 "
                "training families with disc, slab, rod, small and blob; grammar refit on them) beside the "
                "default-trained latent_env of the same seed, on the same episodes; the e-aware scripted oracle "
                "paired where --oracle ran",
        "date": "2026-12-25", "machine": machine(),
        "commands": [
            (f"adaptgrasp reproduce --preset everyday --variants latent_env --seeds {seeds_text} --threads 1   "
             "(grammar, runs, report; seed 0 first, seeds 1 and 2 later side by side, each at 1 torch thread "
             "through learning.train.train on the preset's plan, which is what --threads 1 runs)"),
            *[f"bash benchmarks/scripts/probes/everyday_evals.sh {s}" for s in seeds],
            ("python benchmarks/scripts/probes/iou_by_family.py outputs/reproduce_everyday/grammar "
             "outputs/reproduce_default/grammar"),
            f"python benchmarks/scripts/probes/assemble_everyday.py --seeds {seeds_text}",
        ],
        "grammar_held_out_iou": {"samples_per_family": n, **grammar},
        "per_seed": {str(s): seed_block(s, report) for s in seeds},
    }
    if len(seeds) > 1:
        result["pooled"] = pooled(seeds)
        y = result["pooled"]
        result["targets"] = {
            "ycb_within_5_points_of_oracle": y["all"]["everyday_minus_oracle"] >= -0.05,
            "ycb_at_least_0.90": y["all"]["everyday"] >= 0.90,
            "ycb_flat_within_10_points": y["< 2 cm tall"]["everyday_minus_oracle"] >= -0.10,
            "held_out_seeds_drop_at_most_1_point": y["held_out_seeds"]["everyday_minus_default"] >= -0.01,
            "held_out_families_drop_at_most_1_point": y["held_out_families"]["everyday_minus_default"] >= -0.01,
        }
    name = "everyday_families.json" if len(seeds) > 1 else f"everyday_families_seed{seeds[0]}.json"
    out = Path("benchmarks/results") / name
    out.write_text(json.dumps(result, indent=1) + "\n")
    json.dump(result.get("targets", {}), sys.stdout)


if __name__ == "__main__":
    main()
