"""`adaptgrasp report`: the paper's summary table and 4 x 3 learning-curve grid, from training logs only.

Reads each run folder's config.json (variant, seed), episodes.csv (every finished training episode) and the
TensorBoard scalars (train/actor_loss, train/critic_loss). The success trace is the paper's rolling success S(n)
(window 100 episodes), logged every `log_every` steps as TensorBoard would show it; N_tau and N_first are computed
on that logged trace (Eq. time_to_threshold).
"""

from __future__ import annotations

import csv
import json
import math
import textwrap
from collections import defaultdict
from pathlib import Path

import numpy as np

from adaptgrasp.files import write_atomic, write_json
from adaptgrasp.learning.config import TrainConfig, label_rank
from adaptgrasp.metrics import (
    bootstrap_ci,
    first_crossing,
    rolling_success,
    smooth,
    time_to_threshold,
)

VARIANT_TITLES = {"latent_env": "Latent+Env", "latent": "Latent-only", "visual": "One-shot visual",
                  "state": "State (privileged)", "state_blind": "State (privileged, no e)",
                  "latent_hist": "Latent+estimated e (RMA)", "latent_window": "Latent+history (no e)"}
COLUMNS = ("steps", "S_max", "S_final_smoothed", "S_mean_last_10pct", "N_first_0.95", "N_0.95_W50k",
           "N_0.95_W200k", "R_final")


def _title(label: str) -> str:
    """The paper's name of a run label's variant, with the label's options kept: 'Latent+Env (e_scale 0.25)'."""
    variant, _, options = label.partition(" ")
    return VARIANT_TITLES.get(variant, variant) + (f" {options}" if options else "")


def _read_episodes(run: Path) -> dict[str, np.ndarray]:
    path = run / "episodes.csv"
    if not path.exists():
        raise ValueError(f"{run} has no episodes.csv: not a training run folder (or it has not finished an episode)")
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return {"step": np.array([float(r["step"]) for r in rows]),
            "success": np.array([float(r["success"]) for r in rows]),
            "return": np.array([float(r["return"]) for r in rows])}


def _read_scalars(run: Path, tags=("train/actor_loss", "train/critic_loss")) -> dict[str, tuple[np.ndarray,
                                                                                              np.ndarray]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = {tag: (np.zeros(0), np.zeros(0)) for tag in tags}
    for events in sorted((run / "tensorboard").rglob("events.out.tfevents.*")):
        accumulator = EventAccumulator(str(events), size_guidance={"scalars": 0})
        accumulator.Reload()
        for tag in tags:
            if tag in accumulator.Tags().get("scalars", []):
                values = accumulator.Scalars(tag)
                steps = np.array([v.step for v in values], float)
                vals = np.array([v.value for v in values], float)
                out[tag] = (np.concatenate([out[tag][0], steps]), np.concatenate([out[tag][1], vals]))
    for tag, (steps, vals) in out.items():  # a resumed run writes a second event file; keep the latest per step
        order = np.argsort(steps, kind="stable")
        steps, vals = steps[order], vals[order]
        keep = np.r_[steps[1:] != steps[:-1], True] if len(steps) else np.zeros(0, bool)
        out[tag] = (steps[keep], vals[keep])
    return out


def _logged(steps: np.ndarray, values: np.ndarray, every: int, total: float) -> tuple[np.ndarray, np.ndarray]:
    """The value at the last event <= each logging step (what a scalar logged every `every` steps shows)."""
    grid = np.arange(every, total + 1, every, dtype=float)
    index = np.searchsorted(steps, grid, side="right") - 1
    ok = index >= 0
    return grid[ok], values[index[ok]]


def run_summary(run, window: int = 100, log_every: int = 1000, max_steps: int | None = None) -> dict:
    """The summary-table row of one run, plus the traces the figure draws; max_steps: only the logs up to that
    step (an equal-budget view of longer runs)."""
    run = Path(run)
    config = json.loads((run / "config.json").read_text())
    episodes = _read_episodes(run)
    total = float(config.get("total_steps", episodes["step"][-1] if len(episodes["step"]) else 0))
    total = max(total if len(episodes["step"]) == 0 else min(total, _last_step(run, episodes)), 0)
    if max_steps is not None:
        total = min(total, float(max_steps))
        episodes = {k: v[episodes["step"] <= total] for k, v in episodes.items()}
    ep_steps, rates = rolling_success(episodes["step"], episodes["success"], window)
    steps, success = _logged(ep_steps, rates, log_every, total)
    _, returns = rolling_success(episodes["step"], episodes["return"], window)  # a rolling mean, like ep_rew_mean
    r_steps, ret = _logged(ep_steps, returns, log_every, total)
    last = steps >= 0.9 * total
    row = {
        "variant": TrainConfig.from_dict(config).label, "seed": config["seed"], "run": run.name,
        "steps": float(total),
        "S_max": float(success.max()) if len(success) else math.nan,
        "S_final_smoothed": float(smooth(success)[-1]) if len(success) else math.nan,
        "S_mean_last_10pct": float(success[last].mean()) if last.any() else math.nan,
        "N_first_0.95": first_crossing(steps, success, 0.95),
        "N_0.95_W50k": time_to_threshold(steps, success, 0.95, 50_000),
        "N_0.95_W200k": time_to_threshold(steps, success, 0.95, 200_000),
        "R_final": float(episodes["return"][-window:].mean()) if len(episodes["return"]) else math.nan,
    }
    losses = {tag: (at[at <= total], values[at <= total]) for tag, (at, values) in _read_scalars(run).items()}
    traces = {"success": (steps, success), "return": (r_steps, ret),
              "actor_loss": losses["train/actor_loss"], "critic_loss": losses["train/critic_loss"]}
    return {"row": row, "traces": traces}


def _last_step(run: Path, episodes) -> float:
    """Steps actually trained: the latest checkpoint's step when present, else the last episode's end."""
    from adaptgrasp.learning.runs import latest_checkpoint

    checkpoint = latest_checkpoint(run)
    if checkpoint is not None:
        return float(json.loads((checkpoint / "state.json").read_text())["step"])
    return float(episodes["step"][-1])


def _median_counting_unreached(values: list) -> float | None:
    """Median across seeds of a time to threshold, a run that never reached it counting as later than every run that
    did (the issue's "median of 3 seeds"): defined while the median run reached it, None otherwise."""
    ordered = sorted(v if v is not None and math.isfinite(v) else math.inf for v in values)
    middle = ordered[(len(ordered) - 1) // 2: len(ordered) // 2 + 1]
    return float(np.mean(middle)) if all(math.isfinite(v) for v in middle) else None


def _aggregate(rows: list[dict]) -> dict:
    """Per column: mean, std and a bootstrap 95 % interval across seeds; N columns also count the runs reaching it."""
    out = {"variant": rows[0]["variant"], "seeds": len(rows)}
    for column in COLUMNS:
        values = [r[column] for r in rows]
        finite = [v for v in values if v is not None and math.isfinite(v)]
        entry = {"mean": float(np.mean(finite)) if finite else None,
                 "std": float(np.std(finite, ddof=1)) if len(finite) > 1 else (0.0 if finite else None),
                 "ci95": list(bootstrap_ci(finite)) if finite else None,
                 "per_seed": values}
        if column.startswith("N_"):
            entry["reached"] = f"{len(finite)}/{len(values)}"
            entry["median"] = _median_counting_unreached(values)
        out[column] = entry
    return out


def _cell(entry: dict, column: str) -> str:
    if entry["mean"] is None:
        return "--" + (f" (0/{len(entry['per_seed'])})" if column.startswith("N_") else "")
    scale, unit = (1e6, "M") if column.startswith("N_") or column == "steps" else (1.0, "")
    mean, std = entry["mean"] / scale, (entry["std"] or 0.0) / scale
    text = f"{mean:.3g}{unit}" if column == "steps" else f"{mean:.3f}{unit} +- {std:.3f}"
    if column != "steps" and entry["ci95"] is not None and len(entry["per_seed"]) > 1:
        lo, hi = (v / scale for v in entry["ci95"])
        text += f" [{lo:.3f}, {hi:.3f}]"
    if column.startswith("N_") and entry["reached"] != f"{len(entry['per_seed'])}/{len(entry['per_seed'])}":
        median = "" if entry["median"] is None else f", median {entry['median'] / scale:.3f}{unit}"
        text += f" ({entry['reached']} seeds{median})"
    return text


def report(run_dirs, out_dir, window: int = 100, log_every: int = 1000, max_steps: int | None = None) -> dict:
    """Write summary.{md,csv,json} and learning_curves.{png,pdf} into out_dir; returns the JSON summary.
    max_steps: every run's logs cut at that step (compare runs of different lengths at an equal budget)."""
    runs = [Path(r) for r in run_dirs]
    if not runs:
        raise ValueError("report needs at least one run folder")
    if max_steps is not None and max_steps < log_every:
        raise ValueError(f"report max_steps must be >= log_every ({log_every}), got {max_steps}")
    for run in runs:
        if not (run / "config.json").exists():
            raise ValueError(f"{run} is not a training run folder (no config.json)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    per_variant: dict[str, list] = defaultdict(list)
    for run in runs:
        summary = run_summary(run, window, log_every, max_steps)
        per_variant[summary["row"]["variant"]].append(summary)
    variants = sorted(per_variant, key=label_rank)
    table = {v: _aggregate([s["row"] for s in per_variant[v]]) for v in variants}
    result = {"window_episodes": window, "log_every_steps": log_every, "tau": 0.95, "max_steps": max_steps,
              "variants": table,
              "runs": [s["row"] for v in variants for s in per_variant[v]]}
    write_json(out / "summary.json", result)

    header = ["variant", "seeds", *COLUMNS]
    with (out / "summary.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["variant", "seed", *COLUMNS])
        for row in result["runs"]:
            writer.writerow([row["variant"], row["seed"], *("" if row[c] is None else row[c] for c in COLUMNS)])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for v in variants:
        lines.append("| " + " | ".join([_title(v), str(table[v]["seeds"]),
                                        *(_cell(table[v][c], c) for c in COLUMNS)]) + " |")
    legend = (f"\nS: rolling success over {window} episodes, logged every {log_every} steps; mean +- std across seeds "
              "[bootstrap 95 % interval]; N_first_0.95: first logged step with S >= 0.95; N_0.95_W: sustained "
              "time-to-threshold (Eq. time_to_threshold) with sustain window W; R_final: mean return of the last "
              f"{window} episodes.\n")
    adaptation = _adaptation(runs, out)
    if adaptation:
        result["adaptation"] = adaptation
        write_json(out / "summary.json", result)
        legend += "\n" + _adaptation_section(adaptation)
    write_atomic(out / "summary.md", "\n".join(lines) + "\n" + legend)
    _figure(per_variant, variants, out)
    return result


def _adaptation(runs: list[Path], out: Path) -> list[dict]:
    """Phase 2 of each latent_hist run that has one (`adaptgrasp adapt`): its validation, and the estimate's error
    per entry of e against the step, averaged over the runs (estimate_error.png)."""
    from adaptgrasp.learning.adapt import MODULE_DIR, error_figure

    rows = []
    for run in runs:
        path = run / MODULE_DIR / "adapt.json"
        if path.exists():
            adapt = json.loads(path.read_text())
            rows.append({"run": str(run), "seed": json.loads((run / "config.json").read_text())["seed"],
                         "success_on_estimate": adapt["validation"]["success_on_estimate"],
                         "episodes": adapt["validation"]["episodes"],
                         "final_error": adapt["validation"]["final_error"],
                         "error_by_step": adapt["validation"]["error_by_step"]})
    if rows:
        names = list(rows[0]["final_error"])
        steps = min(len(r["error_by_step"]["step"]) for r in rows)
        curve = {"step": rows[0]["error_by_step"]["step"][:steps],
                 **{n: np.mean([r["error_by_step"][n][:steps] for r in rows], axis=0).tolist() for n in names}}
        error_figure(curve, names, out / "estimate_error.png")
    return rows


def _adaptation_section(rows: list[dict]) -> str:
    names = list(rows[0]["final_error"])
    lines = ["## Adaptation without e (latent_hist, phase 2)", "",
             ("The policy acting on the module's estimate, on its validation episodes, and the estimate's mean "
              "|e_hat - e| at the episode's last step (estimate_error.png: against the step, mean over seeds)."), "",
             "| seed | success on the estimate | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 2)]
    for r in rows:
        lines.append(f"| {r['seed']} | {r['success_on_estimate']:.3f} ({r['episodes']} episodes) | "
                     + " | ".join(f"{r['final_error'][n]:.3f}" for n in names) + " |")
    return "\n".join(lines) + "\n"


def _band(traces: list[tuple[np.ndarray, np.ndarray]]):
    """Mean and std across seeds on a common step grid (each trace interpolated, only where all cover it; one point
    when the traces share only one step)."""
    traces = [(s, v) for s, v in traces if len(s)]
    if not traces:
        return None
    bottom, top = max(s[0] for s, _ in traces), min(s[-1] for s, _ in traces)
    if top < bottom:
        return None
    grid = np.linspace(bottom, top, 200 if top > bottom else 1)
    values = np.stack([np.interp(grid, s, smooth(v)) for s, v in traces])
    return grid, values.mean(0), values.std(0)


def _figure(per_variant: dict, variants: list[str], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = (("success", "success rate"), ("return", "mean return"), ("actor_loss", "actor loss"),
            ("critic_loss", "critic loss"))
    fig, axes = plt.subplots(len(rows), len(variants), figsize=(3.6 * len(variants), 2.4 * len(rows)),
                             squeeze=False, sharex="col")
    for col, variant in enumerate(variants):
        runs = per_variant[variant]
        for row, (key, label) in enumerate(rows):
            ax = axes[row][col]
            band = _band([r["traces"][key] for r in runs])
            if band is not None:
                grid, mean, std = band
                ax.plot(grid / 1e3, mean, color=f"C{col}", lw=1.5, marker="o" if len(grid) == 1 else None)
                if len(runs) > 1:
                    ax.fill_between(grid / 1e3, mean - std, mean + std, color=f"C{col}", alpha=0.25, lw=0)
            if key == "success":
                ax.set_ylim(-0.02, 1.02)
                ax.axhline(0.95, color="0.5", lw=0.8, ls="--")
                title = f"{_title(variant)} ({len(runs)} seed{'s' if len(runs) > 1 else ''})"
                ax.set_title("\n".join(textwrap.wrap(title, 34)), fontsize=9)  # long arm labels wrap, not clip
            if col == 0:
                ax.set_ylabel(label)
            if row == len(rows) - 1:
                ax.set_xlabel("environment steps (k)")
            ax.grid(alpha=0.3)
    fig.tight_layout()
    for suffix in ("png", "pdf"):
        fig.savefig(out / f"learning_curves.{suffix}", dpi=130)
    plt.close(fig)
