"""How good must a policy be for the sustained-success target to be met? Prints JSON.

N_tau with sustain W (adaptgrasp.metrics.time_to_threshold over the rolling success of the last 100 episodes) needs
every logged point of a W-step stretch to be >= tau. A policy whose episodes succeed independently with probability
p still dips below tau now and then by chance. This simulates streams of such episodes (episode lengths drawn
uniformly from --length, the range of the training runs' episode lengths) over --steps environment steps and
reports, for each p, the fraction of streams in which N_tau exists.

    python benchmarks/scripts/sustained_threshold_odds.py [--steps 100000] [--sustain 50000 200000]
"""

import argparse
import json

import numpy as np

from adaptgrasp.metrics import rolling_success, time_to_threshold
from adaptgrasp.sim.bench import machine


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--p", type=float, nargs="+", default=[0.95, 0.96, 0.97, 0.975, 0.98, 0.985, 0.99, 0.995])
    parser.add_argument("--tau", type=float, default=0.95)
    parser.add_argument("--sustain", type=int, nargs="+", default=[50_000, 200_000])
    parser.add_argument("--steps", type=int, default=300_000, help="environment steps per simulated stream")
    parser.add_argument("--length", type=int, nargs=2, default=[12, 22], metavar=("LOW", "HIGH"),
                        help="episode lengths in steps, uniform in [LOW, HIGH)")
    parser.add_argument("--window", type=int, default=100)
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if not all(0 <= p <= 1 for p in args.p) or not 0 < args.tau <= 1:
        parser.error("--p values and --tau must lie in [0, 1] (tau > 0)")
    if args.trials < 1 or args.window < 1 or not 1 <= args.length[0] < args.length[1]:
        parser.error("--trials and --window must be >= 1 and --length LOW < HIGH with LOW >= 1")
    if any(w < 0 or w >= args.steps for w in args.sustain):
        parser.error("--sustain values must lie in [0, --steps)")
    rng = np.random.default_rng(args.seed)
    episodes = 2 * args.steps // args.length[0] + 1
    rows = []
    for p in args.p:
        met = {w: 0 for w in args.sustain}
        for _ in range(args.trials):
            ends = np.cumsum(rng.integers(args.length[0], args.length[1], size=episodes))
            ends = ends[ends <= args.steps]
            steps, values = rolling_success(ends, rng.random(len(ends)) < p, window=args.window)
            for w in args.sustain:
                met[w] += time_to_threshold(steps, values, args.tau, w) is not None
        rows.append({"p": p, **{f"P(N_tau exists), W={w}": round(met[w] / args.trials, 3) for w in args.sustain}})
    print(json.dumps({"command": "python benchmarks/scripts/sustained_threshold_odds.py " + " ".join(
        f"--{k} {' '.join(map(str, v)) if isinstance(v, list) else v}" for k, v in vars(args).items()),
        "machine": machine(), "tau": args.tau, "window_episodes": args.window, "steps": args.steps, "rows": rows},
        indent=1))


if __name__ == "__main__":
    main()
