"""How much can knowing e be worth when the only e-dependent choice is one squeeze force between a slip floor and a
crush ceiling? A Monte Carlo design probe for a space task family (issue 52), printed as JSON.

The hold needs 2 mu_pair F >= margin m (|g| + a) (the floor R, rising with weight over friction); a fragile target
breaks above its crush force C (the ceiling, a property of the target drawn independently of the physics). The
e-aware controller succeeds whenever R <= C; a blind one picks the single F that is best over the distribution and
succeeds when R <= F <= C. Gravity is log-uniform over [-9.81, -0.1] m/s^2, mu_obj uniform [0.05, 1.2], mass scale
log-uniform [0.3, 3] on a nominal 0.04-0.16 kg, pads' friction 1.0; C log-uniform over each tried range. The
worst-cell figure is the aware success in the worst of the 27 cells gravity x mu_obj x mass_scale at their low,
middle and high values (the bench context grid).

    python benchmarks/scripts/squeeze_window_bound.py [--samples 200000]
"""

import argparse
import itertools
import json

import numpy as np

GRAVITY = (0.1, 9.81)
MU_OBJ = (0.05, 1.2)
MASS_SCALE = (0.3, 3.0)
NOMINAL_MASS = (0.04, 0.16)
PAD_FRICTION = 1.0
MARGIN = 1.3
CRUSH_RANGES = ((2, 20), (3, 30), (5, 50), (1, 30), (4, 100))
LIFT_ACCELERATIONS = (1.0, 3.0)
COMBINATIONS = {"mean": lambda mu: (mu + PAD_FRICTION) / 2, "geometric": lambda mu: np.sqrt(mu * PAD_FRICTION)}


def floor(rng, n, accel, combine, cell=None):
    """Hold force floor R of n draws (or of n draws inside one grid cell)."""
    if cell is None:
        g = np.exp(rng.uniform(*np.log(GRAVITY), n))
        mu = rng.uniform(*MU_OBJ, n)
        scale = np.exp(rng.uniform(*np.log(MASS_SCALE), n))
    else:
        g, mu, scale = (np.full(n, v) for v in cell)
    mass = rng.uniform(*NOMINAL_MASS, n) * scale
    return MARGIN * mass * (g + accel) / (2 * COMBINATIONS[combine](mu))


def probe(rng, samples, accel, crush, combine) -> dict:
    R = floor(rng, samples, accel, combine)
    C = np.exp(rng.uniform(*np.log(crush), samples))
    forces = np.exp(np.linspace(np.log(0.01), np.log(100.0), 400))
    blind = [float(((R <= F) & (F <= C)).mean()) for F in forces]
    best = int(np.argmax(blind))
    cells = itertools.product((GRAVITY[0], np.sqrt(GRAVITY[0] * GRAVITY[1]), GRAVITY[1]),
                              (MU_OBJ[0], sum(MU_OBJ) / 2, MU_OBJ[1]),
                              (MASS_SCALE[0], 1.0, MASS_SCALE[1]))
    n = samples // 10
    worst = min(float((floor(rng, n, accel, combine, c) <= np.exp(rng.uniform(*np.log(crush), n))).mean())
                for c in cells)
    aware = float((R <= C).mean())
    return {"lift_acceleration": accel, "crush_range_N": list(crush), "pair_friction": combine,
            "aware": round(aware, 4), "blind": round(blind[best], 4), "blind_force_N": round(float(forces[best]), 3),
            "value_of_context": round(aware - blind[best], 4), "aware_worst_cell": round(worst, 4)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=200_000)
    args = parser.parse_args()
    if args.samples < 1000:
        parser.error(f"--samples must be >= 1000, got {args.samples}")
    rng = np.random.default_rng(0)
    rows = [probe(rng, args.samples, a, c, k) for k in COMBINATIONS for a in LIFT_ACCELERATIONS for c in CRUSH_RANGES]
    feasible = [r for r in rows if r["aware_worst_cell"] >= 0.9]
    print(json.dumps({
        "rows": rows,
        "best_value_with_every_cell_at_0.90": max((r["value_of_context"] for r in feasible), default=None),
        "best_value_overall": max(r["value_of_context"] for r in rows),
    }, indent=1))


if __name__ == "__main__":
    main()
