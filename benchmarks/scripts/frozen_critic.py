"""What freezing the Q networks for the actor loss (`learning.frozen`) saves per SAC update, and that it changes no
number. Prints JSON.

Two copies of each learner are built from the same seed on the same synthetic replay contents: one as the update
runs now (the Q networks frozen for the actor loss), one with `frozen` replaced by a no-op, i.e. SB3's way, where the
actor loss also back-propagates into the critics' weights (gradients the next critic step discards). They are then
timed in alternation (`--repeats` rounds of `--updates` updates each; medians, and the median of the per-round
ratios, which cancels the host's minute-to-minute drift), and, from a common state and the same random draws, run
`--check-updates` updates each, after which every parameter and temperature is compared bit for bit.

Learners: `SplitEntropySAC` with a held target (the x1 arm's update: 45-D observation, 256 x 256, batch 256, fused
Adam) on 1 and 2 torch threads, and the visual variant's `SnapshotSAC` (64 x 64 RGB-D, 2 threads; rounds of
`--updates` / 8 updates, as `adaptgrasp bench sac` times it) unless `--no-visual`.

    python benchmarks/scripts/frozen_critic.py [--repeats 8] [--updates 40] [--check-updates 20] [--no-visual]
"""

import argparse
import contextlib
import json
import time

import numpy as np
import torch
from stable_baselines3.common.logger import configure

from adaptgrasp.learning import split_entropy, visual
from adaptgrasp.learning.bench import split_entropy_model, visual_model
from adaptgrasp.learning.frozen import frozen
from adaptgrasp.sim.bench import machine


@contextlib.contextmanager
def _not_frozen(*modules):
    yield


def _visual_model(seed: int):
    return visual_model(visual.SnapshotSAC, visual.SnapshotSACPolicy, seed)


def _train(model, module, freeze: bool, updates: int) -> float:
    """ms per update of `updates` updates, the module's `frozen` as it is (freeze) or a no-op."""
    module.frozen = frozen if freeze else _not_frozen
    try:
        start = time.perf_counter()
        model.train(gradient_steps=updates, batch_size=256)
        return (time.perf_counter() - start) / updates * 1e3
    finally:
        module.frozen = frozen


def _state(model) -> list[torch.Tensor]:
    tensors = [t for key in ("policy", "actor.optimizer", "critic.optimizer", "ent_coef_optimizer")
               for t in _flatten(_get(model, key).state_dict())]
    return tensors + [getattr(model, name).detach() for name in ("log_ent_coef", "log_held_ent_coef")
                      if hasattr(model, name)]


def _get(model, dotted: str):
    for part in dotted.split("."):
        model = getattr(model, part)
    return model


def _flatten(tree) -> list[torch.Tensor]:
    if isinstance(tree, torch.Tensor):
        return [tree]
    if isinstance(tree, dict):
        return [t for key in sorted(tree, key=str) for t in _flatten(tree[key])]
    if isinstance(tree, (list, tuple)):
        return [t for item in tree for t in _flatten(item)]
    return []


def compare(name: str, build, module, threads: int, repeats: int, updates: int, check_updates: int) -> dict:
    torch.set_num_threads(threads)
    models = {"frozen": build(0), "sb3_way": build(0)}
    for model in models.values():
        model.set_logger(configure(None, []))
    # bit identity: the same state, the same draws, each way
    models["sb3_way"].policy.load_state_dict(models["frozen"].policy.state_dict())
    finals = {}
    for way, model in models.items():
        np.random.seed(1)
        torch.manual_seed(1)
        _train(model, module, way == "frozen", check_updates)
        finals[way] = _state(model)
    identical = len(finals["frozen"]) == len(finals["sb3_way"]) and all(
        torch.equal(a, b) for a, b in zip(finals["frozen"], finals["sb3_way"]))
    for way, model in models.items():  # warm-up
        _train(model, module, way == "frozen", 2)
    times = {way: [] for way in models}
    for _ in range(repeats):
        for way, model in models.items():
            times[way].append(_train(model, module, way == "frozen", updates))
    ratios = np.array(times["frozen"]) / np.array(times["sb3_way"])
    return {"learner": name, "torch_threads": threads, "updates_per_repeat": updates,
            "bit_identical_after_check_updates": identical,
            "median_ms_per_update": {way: round(float(np.median(t)), 2) for way, t in times.items()},
            "median_ratio_frozen_over_sb3_way": round(float(np.median(ratios)), 3),
            "ratio_range": [round(float(ratios.min()), 3), round(float(ratios.max()), 3)]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=8)
    parser.add_argument("--updates", type=int, default=40)
    parser.add_argument("--check-updates", type=int, default=20)
    parser.add_argument("--no-visual", action="store_true")
    args = parser.parse_args()
    for field in ("repeats", "updates", "check_updates"):
        if getattr(args, field) < 1:
            parser.error(f"--{field.replace('_', '-')} must be >= 1, got {getattr(args, field)}")
    settings = [("split_entropy_sac_held_target_mlp", split_entropy_model, split_entropy, 1, args.updates),
                ("split_entropy_sac_held_target_mlp", split_entropy_model, split_entropy, 2, args.updates)]
    if not args.no_visual:
        # the visual learner runs the one update of learning.split_entropy, whose `frozen` is the one to switch
        settings.append(("snapshot_sac_visual", _visual_model, split_entropy, 2, max(1, args.updates // 8)))
    rows = [compare(name, build, module, threads, args.repeats, updates, args.check_updates)
            for name, build, module, threads, updates in settings]
    print(json.dumps({"machine": machine(), "batch_size": 256, "net_arch": [256, 256], "repeats": args.repeats,
                      "check_updates": args.check_updates, "rows": rows},
                     indent=1))


if __name__ == "__main__":
    main()
