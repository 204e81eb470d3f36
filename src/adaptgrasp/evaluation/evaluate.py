"""`adaptgrasp eval RUN`: a trained policy on a fixed, seeded set of episodes under any context shift.

Shift axes (all in `EvalSpec`, each validated before any episode runs):
- objects: the training pool, unseen seeds of the training families, the held-out families, or a mesh folder;
- grippers: training or held-out morphologies;
- physics: fixed values or sampling ranges per parameter, inside or beyond the training ranges, and sweeps of one
  parameter or a grid of two (every cell gets the same episode seeds, so cells differ only by the swept values);
- context e as the policy sees it: Gaussian noise (normalized units), the previous episode's e ("stale"), zeros, or
  the e of other physics values ("claim": a wrong context, the direct test of whether a policy reads e);
- sensor: camera position / look-at jitter, field of view, image noise, resolution;
- clutter: k distractor objects.

Output folder: episodes.jsonl (one record per episode: cell, seed, success, return, length, failure class, physics,
true and observed e, saturation, object with its family and extents, gripper, camera, and how far its last
observations moved) and summary.json (per cell: success with a bootstrap 95 % interval, failure rates, mean return;
which e entries saturated, since beyond the normalization ranges e is clipped at +-1 and the policy cannot tell
further shifts apart; the rate of failures that ended stalled, the policy repeating one action on an unchanging
observation; and the mesh files of a mesh folder it skipped, each with its reason).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adaptgrasp.files import write_atomic, write_json
from adaptgrasp.metrics import bootstrap_ci
from adaptgrasp.sim.physics import ALL_NAMES

OBJECT_SETS = ("train", "held_out_seeds", "held_out_families", "flat_thin", "small_irregular")
GRIPPER_SETS = ("train", "held_out")
E_MODES = ("true", "reset", "stale", "zero", "estimated")
EVAL_SEED = 5_000_000
"""Default first episode seed: disjoint from training (seed * 1000 + ...), periodic evaluation (1,000,000 + i) and
oracle episodes (2,000,000 + ...)."""


def _parse_value(name: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"physics {name}: {text!r} is not a number") from None


def _check_name(name: str, what: str) -> str:
    if name not in ALL_NAMES:
        raise ValueError(f"{what}: unknown physics parameter {name!r}; accepted names {list(ALL_NAMES)}")
    return name


def parse_physics(items) -> tuple[dict[str, float], dict[str, tuple[float, float]]]:
    """'name=value' fixes a parameter, 'name=low:high' samples it uniformly; returns (fixed, ranges)."""
    fixed, ranges = {}, {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"physics {item!r}: expected name=value or name=low:high")
        name = _check_name(name.strip(), "physics")
        if ":" in value:
            low, high = (_parse_value(name, v) for v in value.split(":", 1))
            if low > high:
                raise ValueError(f"physics {name}: low {low} > high {high}")
            ranges[name] = (low, high)
        else:
            fixed[name] = _parse_value(name, value)
    return fixed, ranges


def parse_sweeps(items) -> list[tuple[str, list[float]]]:
    """'name=v1,v2,...' per swept parameter (at most two: a line or a grid)."""
    if len(items) > 2:
        raise ValueError(f"sweep: at most two parameters (a grid), got {len(items)}")
    sweeps = []
    for item in items:
        name, sep, values = item.partition("=")
        if not sep or not values:
            raise ValueError(f"sweep {item!r}: expected name=v1,v2,...")
        name = _check_name(name.strip(), "sweep")
        sweeps.append((name, [_parse_value(name, v) for v in values.split(",")]))
    if len(sweeps) == 2 and sweeps[0][0] == sweeps[1][0]:
        raise ValueError(f"sweep: {sweeps[0][0]} given twice")
    return sweeps


def parse_drift(item: str) -> dict | None:
    """'name=VALUE@START' or 'name=VALUE@START+RAMP' (VALUE a number, or LOW:HIGH drawn per episode): the physics
    entry `name` moves to VALUE from step START on, linearly over RAMP steps (0: at once). '' is no drift."""
    if not item:
        return None
    name, sep, rest = item.partition("=")
    value, at, timing = rest.partition("@")
    if not sep or not at or not value or not timing:
        raise ValueError(f"drift {item!r}: expected name=VALUE@START or name=VALUE@START+RAMP (VALUE or LOW:HIGH)")
    name = _check_name(name.strip(), "drift")
    if name == "crush_strength":
        raise ValueError("drift: crush_strength cannot drift (a material does not change within a grasp)")
    start, _, ramp = timing.partition("+")
    try:
        start, ramp = int(start), int(ramp or 0)
    except ValueError:
        raise ValueError(f"drift {item!r}: START and RAMP must be integers (control steps)") from None
    if start < 0 or ramp < 0:
        raise ValueError(f"drift {item!r}: START and RAMP must be >= 0 control steps")
    low, _, high = value.partition(":")
    low = _parse_value(name, low)
    high = _parse_value(name, high) if high else low
    if low > high:
        raise ValueError(f"drift {name}: low {low} > high {high}")
    return {"parameter": name, "low": low, "high": high, "start": start, "ramp": ramp}


def drift_option(drift: dict, seed: int, ranges) -> dict:
    """The reset option of one episode: the drift's end value drawn from its range (on the task's scale for that
    parameter, log-uniform where the task draws it so), seeded by the episode."""
    low, high = drift["low"], drift["high"]
    u = np.random.default_rng([seed, 17]).uniform()
    if ranges.transform.get(drift["parameter"]) == "log" and low * high > 0:
        to = float(np.sign(low) * np.exp(np.log(abs(low)) + u * (np.log(abs(high)) - np.log(abs(low)))))
    else:
        to = float(low + u * (high - low))
    return {"parameter": drift["parameter"], "to": to, "start": drift["start"], "ramp": drift["ramp"]}


@dataclass(frozen=True)
class EvalSpec:
    """One evaluation: which episodes, under which shift. Defaults: the training distribution."""

    episodes: int = 100
    """Episodes per cell (a sweep has one cell per value, a grid one per pair)."""
    seed: int = EVAL_SEED
    """Episode seeds are seed, seed + 1, ... (the same in every cell)."""
    objects: str = "train"
    """'train', 'held_out_seeds' (unseen seeds of the run's training families), 'held_out_families', 'flat_thin' (the
    disc, slab and rod families), 'small_irregular' (small, blob), a third-party set fetched by `adaptgrasp data
    third-party` ('ycb'), or a folder of OBJ/STL meshes."""
    grippers: str = "train"
    """'train' or 'held_out' (morphology ids >= 100,000)."""
    physics: tuple[str, ...] = ()
    """'name=value' (fixed) or 'name=low:high' (uniform), e.g. mu_obj=0.05 or gravity_z=-20:-1.62; beyond the
    training ranges is allowed (e then saturates)."""
    sweep: tuple[str, ...] = ()
    """'name=v1,v2,...': one parameter swept, or two for a grid (e.g. mu_obj=0.2,0.7,1.2 mass_scale=0.6,1.1,1.6)."""
    drift: str = ""
    """A context that drifts within the episode: 'name=VALUE@START[+RAMP]', e.g. mass_scale=2:5@12 (the mass moves
    to a value drawn from 2..5 at step 12) or gravity_z=-9.81@0+25 (a gravity ramp over 25 steps); recorded per
    episode. e follows it at every step for e_mode 'true'; 'reset' holds the reset's e (a stale context)."""
    e_noise: float = 0.0
    """Std of Gaussian noise on the e the policy sees (normalized units; clipped to [-1, 1])."""
    e_mode: str = "true"
    """'true' (at every step), 'reset' (read at the reset and held: stale under a drift), 'stale' (the previous
    episode's e: a context estimate that did not update), 'zero', or 'estimated'
    (a latent_hist run only: e estimated at each step from the episode's history by its adaptation module,
    `adaptgrasp adapt`)."""
    e_claim: tuple[str, ...] = ()
    """'name=value': the policy sees the e of the true physics with these values put in, e.g. mu_obj=1.2
    mass_scale=0.6 tells it "grippy and light" whatever the episode is (needs e_mode 'true')."""
    camera_jitter: float = 0.0
    """Std (m) of the camera position and look-at offsets per episode."""
    fovy: float | None = None
    """Vertical field of view (degrees); None keeps the training camera's."""
    image_noise: float = 0.0
    """Std of RGB pixel noise (uint8 units); depth gets image_noise / 255 * 0.01 m."""
    resolution: int = 128
    """Snapshot side in pixels (the visual variant needs a multiple of 64)."""
    clutter: int = 0
    """Distractor objects beside the target."""
    strict: bool = False
    """With a mesh folder as objects: refuse it at its first unusable file (default: skip such files, listing each
    with its reason in summary.json)."""
    oracle: bool = False
    """Also run the e-aware scripted oracle on the same episodes (oracle.jsonl): success by target shape, the
    policy beside the oracle, with the paired gap (summary.json's by_shape)."""

    def __post_init__(self):
        from adaptgrasp.checks import require_ints

        require_ints("eval", self, {"episodes": 1, "seed": 0, "resolution": 16, "clutter": 0})
        if self.clutter > 6:
            raise ValueError(f"eval.clutter must lie in [0, 6], got {self.clutter}")
        from adaptgrasp.sim.objects.third_party import SETS as THIRD_PARTY_SETS

        # A third-party set must be fetched (the error names the command that fetches it).
        if self._mesh_folder() is None and self.objects not in OBJECT_SETS:
            raise ValueError(f"eval.objects must be one of {list(OBJECT_SETS)}, a third-party set "
                             f"{sorted(THIRD_PARTY_SETS)} or a folder of meshes, got {self.objects!r}")
        if self.grippers not in GRIPPER_SETS:
            raise ValueError(f"eval.grippers must be one of {list(GRIPPER_SETS)}, got {self.grippers!r}")
        if self.e_mode not in E_MODES:
            raise ValueError(f"eval.e_mode must be one of {list(E_MODES)}, got {self.e_mode!r}")
        for name in ("e_noise", "camera_jitter", "image_noise"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"eval.{name} must be a finite number >= 0, got {value}")
        if self.fovy is not None and not 5 <= self.fovy <= 150:
            raise ValueError(f"eval.fovy must lie in [5, 150] degrees, got {self.fovy}")
        claim_fixed, claim_ranges = parse_physics(self.e_claim)
        if claim_ranges:
            raise ValueError(f"eval.e_claim takes fixed values (name=value), got ranges for {sorted(claim_ranges)}")
        parse_drift(self.drift)
        if self.e_mode == "estimated" and self.e_noise:
            raise ValueError("eval.e_noise applies to a given e, not to e_mode 'estimated'")
        if claim_fixed and self.e_mode != "true":
            raise ValueError(f"eval.e_claim needs e_mode 'true', got {self.e_mode!r}")
        fixed, ranges = parse_physics(self.physics)
        swept = [name for name, _ in parse_sweeps(self.sweep)]
        clash = sorted(set(swept) & (set(fixed) | set(ranges)))
        if clash:
            raise ValueError(f"eval: {clash} both swept and set in physics; choose one")

    def cells(self) -> list[dict[str, float]]:
        """The forced physics of each cell: the fixed values plus one combination of swept values."""
        fixed, _ = parse_physics(self.physics)
        sweeps = parse_sweeps(self.sweep)
        if not sweeps:
            return [dict(fixed)]
        names = [name for name, _ in sweeps]
        return [{**fixed, **dict(zip(names, values))} for values in itertools.product(*(v for _, v in sweeps))]

    def _mesh_folder(self) -> Path | None:
        """The folder of meshes `objects` names (a fetched third-party set, or a folder), or None for a named
        procedural set."""
        from adaptgrasp.sim.objects.third_party import SETS as THIRD_PARTY_SETS
        from adaptgrasp.sim.objects.third_party import folder_of

        if self.objects in THIRD_PARTY_SETS:
            return folder_of(self.objects)
        return Path(self.objects) if self.objects not in OBJECT_SETS and Path(self.objects).is_dir() else None

    def seen_in_training(self, base) -> list[str]:
        """The families of a named family set (e.g. 'flat_thin') whose evaluated shapes the run's training task
        `base` drew too (same families, overlapping seeds): there the set measures training shapes, and
        'held_out_seeds' the unseen ones."""
        overrides = self.task_overrides(base)
        if "object_seeds" not in overrides:  # the training set itself, or a mesh folder
            return []
        (start, stop), (train_start, train_stop) = overrides["object_seeds"], base.object_seeds
        if start >= train_stop or train_start >= stop:
            return []
        return [f for f in overrides["object_families"] if f in base.object_families]

    def task_overrides(self, base) -> dict:
        """TaskConfig fields of this shift, on top of the run's training task `base`."""
        from adaptgrasp.grammar.dataset import HELD_OUT_OBJECT_SEEDS
        from adaptgrasp.sim.grippers import held_out_ids
        from adaptgrasp.sim.objects import (
            FLAT_THIN_FAMILIES,
            HELD_OUT_FAMILIES,
            SMALL_IRREGULAR_FAMILIES,
        )

        overrides: dict = {}
        if self.objects == "held_out_seeds":
            overrides.update(object_families=base.object_families, object_seeds=HELD_OUT_OBJECT_SEEDS, object_ids=())
        elif self.objects == "held_out_families":
            overrides.update(object_families=HELD_OUT_FAMILIES, object_seeds=(0, 200), object_ids=())
        elif self.objects == "flat_thin":
            overrides.update(object_families=FLAT_THIN_FAMILIES, object_seeds=(0, 200), object_ids=())
        elif self.objects == "small_irregular":
            overrides.update(object_families=SMALL_IRREGULAR_FAMILIES, object_seeds=(0, 200), object_ids=())
        elif self.objects != "train":
            overrides.update(mesh_folder=str(self._mesh_folder()), mesh_folder_strict=self.strict, object_ids=())
        if self.grippers == "held_out":
            overrides["gripper_ids"] = tuple(held_out_ids(100))
        _, ranges = parse_physics(self.physics)
        if ranges:
            overrides.update(randomize_physics=True, physics_ranges=dataclasses.replace(
                base.physics_ranges, bounds={**base.physics_ranges.bounds, **ranges}))
        sensor = dataclasses.replace(base.sensor, width=self.resolution, height=self.resolution,
                                     position_jitter=self.camera_jitter, lookat_jitter=self.camera_jitter,
                                     rgb_noise=self.image_noise, depth_noise=self.image_noise / 255 * 0.01)
        overrides["sensor"] = sensor
        if self.fovy is not None:
            overrides["camera"] = dataclasses.replace(base.camera, fovy=self.fovy)
        overrides["clutter"] = self.clutter
        return overrides


def _camera(info: dict) -> dict | None:
    snapshot = info.get("snapshot")
    if snapshot is None:
        return None
    k = np.asarray(snapshot["intrinsics"])
    height = np.asarray(snapshot["depth"]).shape[0]
    return {"position": [round(float(v), 5) for v in snapshot["camera_position"]],
            "fovy_deg": round(float(np.degrees(2 * np.arctan(height / (2 * k[1, 1])))), 3),
            "resolution": int(height)}


STALLED_STEPS = 10
STALL_TOLERANCE = 0.05
"""A failed episode ended stalled when none of its last STALLED_STEPS observations differs from the final one by more
than this in any entry, in policy-input units (p_t's displacement is symlog'd: 0.05 is 0.75 mm at 1 cm from the
object and 5 mm at 10 cm; its other entries are in decimetres, 0.05 is 5 mm). Measured on the 300k latent_env
policy with p_t in decimetres: stalled failures (a held object pressed onto the table until time ran out) moved
0.0004-0.014, moving episodes 0.7-1.5; a gripper left still beside an object it never touches reads up to 0.023
(the object settling by 0.3 mm, seen 1 cm away)."""


def _tail_motion(observations: list) -> float:
    """The largest deviation of the last observations from the final one: a deterministic policy whose observation
    stops changing repeats its action and stays put. Dict observations compare their vector entries (the visual
    snapshot is constant anyway)."""
    def vector(o):
        return np.concatenate([np.ravel(v) for k, v in sorted(o.items()) if k != "image"]) if isinstance(o, dict) \
            else np.ravel(o)

    last = vector(observations[-1])
    return float(max(np.abs(vector(o) - last).max() for o in observations))


def run_episodes(policy, env, spec: EvalSpec, progress: bool = False, desc: str = "eval") -> list[dict]:
    """Every cell's episodes (through `sim.episodes.run_episode`) with `policy`: a trained model (its deterministic
    action) or an episode-runner policy (e.g. the scripted oracle); one record per episode."""
    from tqdm import tqdm

    from adaptgrasp.sim.episodes import ModelPolicy, run_episode

    cells = spec.cells()
    drift = parse_drift(spec.drift)
    records = []
    agent = policy if hasattr(policy, "act") else ModelPolicy(policy)
    bar = tqdm(total=len(cells) * spec.episodes, disable=not progress, desc=desc, unit="ep")
    for c, forced in enumerate(cells):
        for i in range(spec.episodes):
            seen = deque(maxlen=STALLED_STEPS + 1)  # only the tail is judged

            def keep(obs, action, next_obs, *_):
                if not seen:
                    seen.append(obs)  # the reset's observation
                seen.append(next_obs)

            options = {"physics": forced} if forced else {}
            if drift is not None:
                options["drift"] = drift_option(drift, spec.seed + i, env.unwrapped.config.physics_ranges)
            record, first = run_episode(env, agent, spec.seed + i, options or None, keep)
            records.append({
                "cell": c, "cell_physics": forced, **record, "tail_motion": round(_tail_motion(list(seen)), 6),
                "e": [round(float(v), 5) for v in first["e_true"]],
                "e_observed": [round(float(v), 5) for v in first["e"]],
                "e_saturated": [name for name, flag in env.unwrapped.e_saturated.items() if flag],
                "object_family": env.unwrapped.target.family,
                "object_extents": [round(float(v), 5) for v in env.unwrapped.target.extents],
                "camera": _camera(first),
                **({"drift": first["drift"]} if "drift" in first else {}),
            })
            bar.update()
    bar.close()
    return records


SHAPE_BINS = {"height": (0.0, 0.02, 0.03, math.inf), "width": (0.0, 0.02, 0.04, math.inf)}
"""Target height (extents[2]) and grasp width (extents[1], the narrower horizontal extent) bins of by_shape, m."""


def _bin_name(edges: tuple[float, float]) -> str:
    low, high = (f"{100 * v:g}" if math.isfinite(v) else "" for v in edges)
    return f"< {high} cm" if low == "0" else f">= {low} cm" if not high else f"{low}-{high} cm"


def shape_table(records: list[dict], oracle: list[dict] | None = None) -> dict:
    """Success by target height, grasp width and family (or source), with bootstrap 95 % intervals; with the
    oracle's records of the same episodes (same cell and seed), its success beside and the paired gap."""
    paired = {(r["cell"], r["seed"]): r for r in oracle or []}

    def row(name: str, rows: list[dict]) -> dict:
        success = [float(r["success"]) for r in rows]
        entry = {"bin": name, "episodes": len(rows), "success": round(float(np.mean(success)), 4),
                 "ci95": [round(v, 4) for v in bootstrap_ci(success)]}
        if oracle is not None:
            theirs = [float(paired[(r["cell"], r["seed"])]["success"]) for r in rows]
            gap = [t - s for s, t in zip(success, theirs)]
            entry.update(oracle_success=round(float(np.mean(theirs)), 4),
                         oracle_ci95=[round(v, 4) for v in bootstrap_ci(theirs)],
                         gap=round(float(np.mean(gap)), 4), gap_ci95=[round(v, 4) for v in bootstrap_ci(gap)])
        return entry

    if oracle is not None and set(paired) != {(r["cell"], r["seed"]) for r in records}:
        raise ValueError("shape_table: the oracle's records are not of the same episodes")
    table: dict = {"all": [row("all", records)]}
    for key, edges in SHAPE_BINS.items():
        axis = 2 if key == "height" else 1
        table[key] = [row(_bin_name((lo, hi)), rows) for lo, hi in zip(edges, edges[1:])
                      if (rows := [r for r in records if lo <= r["object_extents"][axis] < hi])]
    families = sorted({r["object_family"] for r in records})
    table["family"] = [row(f, [r for r in records if r["object_family"] == f]) for f in families]
    return table


def summarize(records: list[dict], spec: EvalSpec) -> dict:
    cells = []
    for c, forced in enumerate(spec.cells()):
        rows = [r for r in records if r["cell"] == c]
        success = [float(r["success"]) for r in rows]
        failures: dict[str, int] = {}
        for r in rows:
            failures[r["failure"]] = failures.get(r["failure"], 0) + 1
        low, high = bootstrap_ci(success)
        cells.append({"physics": forced, "episodes": len(rows), "success_rate": float(np.mean(success)),
                      "success_ci95": [low, high], "mean_return": float(np.mean([r["return"] for r in rows])),
                      "mean_length": float(np.mean([r["length"] for r in rows])),
                      "outcome_rates": {k: v / len(rows) for k, v in sorted(failures.items())},
                      "e_saturated_fraction": float(np.mean([bool(r["e_saturated"]) for r in rows]))})
    saturated = sorted({name for r in records for name in r["e_saturated"]})
    success = [float(r["success"]) for r in records]
    stalled = [r for r in records if not r["success"] and r["length"] > STALLED_STEPS
               and r.get("tail_motion", math.inf) < STALL_TOLERANCE]
    summary = {"spec": dataclasses.asdict(spec), "episodes": len(records),
               "success_rate": float(np.mean(success)), "success_ci95": list(bootstrap_ci(success)),
               "stalled_rate": len(stalled) / len(records),
               "stalled_failures": {k: sum(r["failure"] == k for r in stalled)
                                    for k in sorted({r["failure"] for r in stalled})},
               "cells": cells, "e_saturated_parameters": saturated}
    if saturated:
        summary["note"] = (f"e saturated at +-1 for {saturated} in some episodes: those physics lie beyond the "
                           "normalization ranges, so the policy sees them as the range edge")
    return summary


def evaluate_run(run_dir, out_dir, spec: EvalSpec = EvalSpec(), progress: bool = True,
                 step: int | None = None) -> dict:
    """Evaluate a training run's policy at `step` (default its newest; learning.train.load_policy) under `spec`;
    writes out_dir/episodes.jsonl and out_dir/summary.json (an existing non-empty out_dir is refused: results are
    never overwritten). The summary's policy_step says which policy that was, pinned_step whether one was asked for."""
    from adaptgrasp.learning.runs import load_policy, model_at, read_config
    from adaptgrasp.learning.variants import (
        ContextShift,
        make_variant_env,
        run_env_kwargs,
    )

    run, out = Path(run_dir), Path(out_dir)
    config = read_config(run)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} already holds results; choose another --out")
    base = config.task_config()
    spec.cells()  # argument errors now, before loading anything
    model_at(run, step)  # a missing step too
    import torch

    torch.set_num_threads(1)  # one observation at a time: more threads only contend with parallel evaluations
    shift = {"noise": spec.e_noise, "mode": spec.e_mode, "seed": spec.seed, "claim": parse_physics(spec.e_claim)[0]}
    module = None
    if spec.e_mode == "estimated":
        from adaptgrasp.learning import adapt

        if config.variant != "latent_hist":
            raise ValueError(f"eval.e_mode 'estimated' needs a latent_hist run, got a {config.variant} run")
        module = adapt.AdaptationModule.load(run / adapt.MODULE_DIR)
        shift["mode"] = "true"

    def inner(env):
        shifted = ContextShift(env, **shift)
        return shifted if module is None else adapt.EstimatedContext(shifted, module)

    policy = load_policy(run, step)
    env = make_variant_env(**run_env_kwargs(config, base.replace(**spec.task_overrides(base))), inner=inner)
    skipped = env.unwrapped.skipped_meshes
    try:
        records = run_episodes(policy, env, spec, progress)
        oracle = None
        if spec.oracle:  # the same episodes, the same runner: the e-aware scripted oracle
            from adaptgrasp.sim.scripted import Oracle, controller_for

            oracle = run_episodes(Oracle(controller_for(env.unwrapped.config)), env, spec, progress, desc="oracle")
    finally:
        env.close()
    summary = {"run": str(run), "variant": config.variant, "label": config.label, "seed": config.seed,
               "policy_step": int(policy.num_timesteps), "pinned_step": step, "train_config": config.to_dict(),
               **summarize(records, spec), "skipped_meshes": skipped,
               "families_seen_in_training": spec.seen_in_training(base),
               "by_shape": shape_table(records, oracle)}
    if oracle is not None:
        summary["oracle_success_rate"] = float(np.mean([r["success"] for r in oracle]))
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "episodes.jsonl", "".join(json.dumps(r) + "\n" for r in records))
    if oracle is not None:
        write_atomic(out / "oracle.jsonl", "".join(json.dumps(r) + "\n" for r in oracle))
    write_json(out / "summary.json", summary)
    return summary


def read_records(path) -> list[dict]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]
