"""How much of a SAC update is matrix multiplication, and how fast this host multiplies: the floor under the update's
time, and so under training's environment steps per second at a given update ratio. Prints JSON.

The x1 arm's learner (`learning.bench.split_entropy_model`: `SplitEntropySAC` with a held target, 48-D observation as
latent_env's, 256 x 256, batch 256, fused Adam) runs `--updates` updates under torch's profiler with shapes recorded.
Every matrix product it calls (aten::mm, aten::addmm, aten::bmm) is then timed alone at its own shapes
(`--gemm-repeats` calls each, median of 5 rounds, on contiguous inputs: the backward pass multiplies some
transposed, and at 256 x 256 such a product measured 6-14 % slower alone), which gives the time the update would take
if it did nothing but its matrix products at this host's speed. The update's own time is the median of `--repeats`
calls of `--updates` updates, taken without the profiler. Both on 1 and 2 torch threads.

    python benchmarks/scripts/update_floor.py [--updates 40] [--repeats 8] [--gemm-repeats 200]
"""

import argparse
import collections
import json
import time

import numpy as np
import torch
from stable_baselines3.common.logger import configure
from torch.profiler import ProfilerActivity, profile

from adaptgrasp.learning.bench import split_entropy_model
from adaptgrasp.sim.bench import machine

GEMMS = ("aten::mm", "aten::addmm", "aten::bmm")
UPDATES_PER_ENV_STEP = 4 / 8  # TrainConfig's defaults: gradient_steps 4 per vectorized step of 8 environments


def _gemm_calls(model, updates: int) -> collections.Counter:
    """(op, input shapes) -> calls per update, from the profiler."""
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        model.train(gradient_steps=updates, batch_size=256)
    calls = collections.Counter()
    for event in prof.events():
        if event.name in GEMMS:
            calls[(event.name, tuple(tuple(s) for s in event.input_shapes if s))] += 1
    return collections.Counter({key: n / updates for key, n in calls.items()})


def _time_gemm(op: str, shapes: tuple, repeats: int) -> float:
    """Median microseconds per call of op at these input shapes, over 5 rounds of `repeats` calls."""
    tensors = [torch.randn(*shape) for shape in shapes]
    fn = {"aten::mm": torch.mm, "aten::addmm": torch.addmm, "aten::bmm": torch.bmm}[op]
    for _ in range(10):
        fn(*tensors)
    rounds = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeats):
            fn(*tensors)
        rounds.append((time.perf_counter() - start) / repeats * 1e6)
    return float(np.median(rounds))


def _flops(op: str, shapes: tuple) -> float:
    a, b = shapes[-2], shapes[-1]
    batch = a[0] if op == "aten::bmm" else 1
    m, k = a[-2], a[-1]
    return 2.0 * batch * m * k * b[-1]


def measure(threads: int, updates: int, repeats: int, gemm_repeats: int) -> dict:
    torch.set_num_threads(threads)
    model = split_entropy_model(0, obs_dim=48)
    model.set_logger(configure(None, []))
    model.train(gradient_steps=4, batch_size=256)  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.train(gradient_steps=updates, batch_size=256)
        times.append((time.perf_counter() - start) / updates * 1e3)
    update_ms = float(np.median(times))
    calls = _gemm_calls(model, updates)
    rows, gemm_ms, gflop = [], 0.0, 0.0
    for (op, shapes), per_update in sorted(calls.items(), key=lambda kv: -kv[1] * _flops(*kv[0])):
        us = _time_gemm(op, shapes, gemm_repeats)
        gemm_ms += per_update * us / 1e3
        gflop += per_update * _flops(op, shapes) / 1e9
        rows.append({"op": op, "input_shapes": [list(s) for s in shapes], "calls_per_update": round(per_update, 2),
                     "us_per_call_alone": round(us, 1), "gflops_alone": round(_flops(op, shapes) / us / 1e3, 1)})
    return {"torch_threads": threads, "update_ms_median": round(update_ms, 2),
            "update_ms_range": [round(min(times), 2), round(max(times), 2)],
            "gemm_calls_per_update": round(sum(calls.values()), 1), "gemm_gflop_per_update": round(gflop, 3),
            "gemm_ms_per_update_at_measured_speed": round(gemm_ms, 2),
            "gemm_share_of_update": round(gemm_ms / update_ms, 3),
            "gemm_gflops_overall": round(gflop / gemm_ms * 1e3, 1),
            "env_steps_per_s_if_the_update_were_its_gemms_only": round(1e3 / (UPDATES_PER_ENV_STEP * gemm_ms), 1),
            "env_steps_per_s_if_the_update_were_all_the_work": round(1e3 / (UPDATES_PER_ENV_STEP * update_ms), 1),
            "gemms": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--updates", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=8)
    parser.add_argument("--gemm-repeats", type=int, default=200)
    args = parser.parse_args()
    for field in ("updates", "repeats", "gemm_repeats"):
        if getattr(args, field) < 1:
            parser.error(f"--{field.replace('_', '-')} must be >= 1, got {getattr(args, field)}")
    threads_before = torch.get_num_threads()
    try:
        rows = [measure(threads, args.updates, args.repeats, args.gemm_repeats) for threads in (1, 2)]
    finally:
        torch.set_num_threads(threads_before)
    print(json.dumps({"machine": machine(), "learner": "SplitEntropySAC, held target -3, obs 48, 256 x 256, batch 256",
                      "updates_per_env_step": UPDATES_PER_ENV_STEP, "updates": args.updates, "repeats": args.repeats,
                      "gemm_repeats": args.gemm_repeats, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
