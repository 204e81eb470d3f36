"""`adaptgrasp robustness EVAL...`: what `adaptgrasp eval` folders say, across variants and seeds.

- failure modes: outcome rates binned by each physics parameter (the paper's slip at low friction, insufficient lift
  at high effective mass, mistiming under damping / gravity), as a table and a figure;
- every evaluation: success per cell with the mean +- std across training seeds and a bootstrap 95 % interval
  (episodes resampled within seeds); sweeps as success-vs-parameter curves with interval bands, grids as heatmaps;
- paired comparisons: for two variants evaluated on the same spec, the success difference over matched episodes
  (same cell, same episode seed; averaged over each variant's seeds) with a bootstrap 95 % interval, so "A beats B"
  is a measured statement;
- robustness.html: one self-contained page with the PNG figures beside it.
"""

from __future__ import annotations

import dataclasses
import html
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from adaptgrasp.evaluation.evaluate import EvalSpec, read_records, shape_table
from adaptgrasp.files import write_atomic, write_json
from adaptgrasp.learning.config import TrainConfig, label_rank
from adaptgrasp.metrics import bootstrap_ci
from adaptgrasp.sim.physics import ALL_NAMES

FAILURE_PARAMETERS = ("mu_obj", "mass_scale", "gravity_z", "damping_lin")
"""The physics the paper's failure modes are about (friction, effective mass, gravity, damping)."""
OUTCOMES = ("none", "slip", "insufficient_lift", "missed", "knocked_off", "no_grasp", "sim_unstable")
"""'none' is success."""


def load_eval(folder) -> dict:
    folder = Path(folder)
    summary_path, records_path = folder / "summary.json", folder / "episodes.jsonl"
    if not summary_path.exists() or not records_path.exists():
        raise ValueError(f"{folder} is not an `adaptgrasp eval` folder (needs summary.json and episodes.jsonl)")
    summary = json.loads(summary_path.read_text())
    oracle_path = folder / "oracle.jsonl"
    return {"folder": folder, "summary": summary, "records": read_records(records_path),
            "oracle": read_records(oracle_path) if oracle_path.exists() else None,
            "variant": _label(summary) + _at_step(summary), "seed": summary["seed"],
            "spec_key": _spec_key(summary["spec"])}


def _label(summary: dict) -> str:
    """The evaluated run's arm (TrainConfig.label): from the run's config.json when that folder is here, else from
    the training config the evaluation stored, so a label rule added later applies to older evaluations too."""
    config = Path(summary.get("run", "")) / "config.json"
    if summary.get("run") and config.is_file():
        return TrainConfig.from_dict(json.loads(config.read_text())).label
    if "train_config" not in summary:
        raise ValueError(f"evaluation of {summary.get('run')!r} stores no training config: it predates this version")
    return TrainConfig.from_dict(summary["train_config"]).label


def _at_step(summary: dict) -> str:
    """' @40k' for an evaluation of a run's policy at a chosen step (eval --step): one run at two steps is two arms.
    An evaluation of the newest policy adds nothing, so seeds whose runs ended at their budgets stay one arm."""
    step = summary.get("pinned_step")
    if step is None:
        return ""
    return f" @{step // 1000}k" if step % 1000 == 0 else f" @{step}"


def _spec_key(spec: dict) -> str:
    """The shift an evaluation measured; fields its version did not have yet count as their defaults, so older and
    newer evaluations of the same shift group together."""
    defaults = json.loads(json.dumps(dataclasses.asdict(EvalSpec())))
    return json.dumps({**defaults, **spec}, sort_keys=True)


def failure_modes(records: list[dict], parameter: str, bins: int = 4) -> list[dict]:
    """Outcome rates in `bins` equal-count bins of one physics parameter (fewer when values repeat)."""
    if parameter not in ALL_NAMES:
        raise ValueError(f"parameter {parameter!r}: accepted {list(ALL_NAMES)}")
    if not records:
        return []
    values = np.array([r["physics"][parameter] for r in records])
    edges = np.unique(np.quantile(values, np.linspace(0, 1, bins + 1)))
    if len(edges) == 1:
        edges = np.array([edges[0], edges[0]])
    index = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, len(edges) - 2)
    rows = []
    for b in range(len(edges) - 1):
        members = [r for r, i in zip(records, index) if i == b]
        if not members:
            continue
        counts = defaultdict(int)
        for r in members:
            counts[r["failure"]] += 1
        rows.append({"parameter": parameter, "low": float(edges[b]), "high": float(edges[b + 1]),
                     "episodes": len(members), "success_rate": counts["none"] / len(members),
                     "rates": {o: counts[o] / len(members) for o in OUTCOMES}})
    return rows


def seeded_success(evals: list[dict], cell: int) -> dict:
    """Success of one cell over several training seeds: mean +- std of the per-seed rates and a bootstrap
    interval that resamples episodes within each seed."""
    per_seed = [[float(r["success"]) for r in e["records"] if r["cell"] == cell] for e in evals]
    rates = [float(np.mean(s)) for s in per_seed if s]
    rng = np.random.default_rng(0)
    draws = np.mean([np.array(s)[rng.integers(len(s), size=(2000, len(s)))].mean(axis=1)
                     for s in per_seed if s], axis=0)
    return {"mean": float(np.mean(rates)), "std": float(np.std(rates, ddof=1)) if len(rates) > 1 else 0.0,
            "ci95": [float(np.quantile(draws, 0.025)), float(np.quantile(draws, 0.975))], "seeds": len(rates),
            "episodes": int(sum(len(s) for s in per_seed))}


PAIRED_METRICS = ("success", "return", "length")


def paired_difference(evals_a: list[dict], evals_b: list[dict], metric: str = "success") -> dict:
    """metric(A) - metric(B) over episodes matched by (cell, episode seed), each side averaged over its seeds.
    A and B are two variants under one shift, or one policy under two shifts of the same episodes (true vs wrong e)."""
    if metric not in PAIRED_METRICS:
        raise ValueError(f"metric must be one of {list(PAIRED_METRICS)}, got {metric!r}")

    def by_episode(evals):
        table = defaultdict(list)
        for e in evals:
            for r in e["records"]:
                table[(r["cell"], r["seed"])].append(float(r[metric]))
        return {k: float(np.mean(v)) for k, v in table.items()}

    a, b = by_episode(evals_a), by_episode(evals_b)
    keys = sorted(set(a) & set(b))
    if not keys:
        raise ValueError("the two evaluations share no (cell, episode seed): evaluate both with the same spec")
    diffs = [a[k] - b[k] for k in keys]
    low, high = bootstrap_ci(diffs)
    return {"metric": metric, "difference": float(np.mean(diffs)), "ci95": [low, high], "pairs": len(keys),
            f"a_{metric}": float(np.mean([a[k] for k in keys])), f"b_{metric}": float(np.mean([b[k] for k in keys]))}


def compare(a_dirs, b_dirs, metrics=PAIRED_METRICS) -> dict:
    """Paired differences A - B of `adaptgrasp eval` folders (several per side: seeds), one entry per metric."""
    evals_a, evals_b = [load_eval(d) for d in a_dirs], [load_eval(d) for d in b_dirs]
    return {"a": [str(d) for d in a_dirs], "b": [str(d) for d in b_dirs],
            **{m: paired_difference(evals_a, evals_b, m) for m in metrics}}


def _failure_figure(per_variant: dict[str, list[dict]], out: Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    variants = sorted(per_variant, key=label_rank)
    fig, axes = plt.subplots(len(variants), len(FAILURE_PARAMETERS), figsize=(3.2 * len(FAILURE_PARAMETERS),
                             2.6 * len(variants)), squeeze=False, sharey=True)
    colors = plt.get_cmap("tab10")
    for row, variant in enumerate(variants):
        records = per_variant[variant]
        for col, parameter in enumerate(FAILURE_PARAMETERS):
            ax = axes[row][col]
            bins = failure_modes(records, parameter)
            x = np.arange(len(bins))
            bottom = np.zeros(len(bins))
            for k, outcome in enumerate(OUTCOMES):
                heights = np.array([b["rates"][outcome] for b in bins])
                ax.bar(x, heights, bottom=bottom, color=colors(k), label="success" if outcome == "none" else outcome)
                bottom += heights
            ax.set_xticks(x, [f"{b['low']:.2g}-{b['high']:.2g}" for b in bins], fontsize=7)
            ax.set_title(f"{variant}: {parameter}", fontsize=9)
    axes[0][0].set_ylabel("fraction of episodes")
    axes[0][-1].legend(fontsize=7, loc="upper right", bbox_to_anchor=(1.9, 1.0))
    fig.tight_layout()
    name = "failure_modes.png"
    fig.savefig(out / name, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return name


def _sweep_figure(title: str, cells: list[dict], groups: dict[str, list[dict]], out: Path, index: int) -> str | None:
    """A line with interval bands for a 1-parameter sweep, a heatmap per variant for a 2-parameter grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    swept = [k for k in cells[0]["physics"] if len({json.dumps(c["physics"][k]) for c in cells}) > 1]
    if len(swept) == 1:
        name = swept[0]
        fig, ax = plt.subplots(figsize=(5, 3.4))
        for variant, evals in sorted(groups.items(), key=lambda g: label_rank(g[0])):
            x = [c["physics"][name] for c in cells]
            stats = [seeded_success(evals, i) for i in range(len(cells))]
            order = np.argsort(x)
            xs = np.array(x)[order]
            ax.plot(xs, [stats[i]["mean"] for i in order], marker="o", label=variant)
            ax.fill_between(xs, [stats[i]["ci95"][0] for i in order], [stats[i]["ci95"][1] for i in order], alpha=0.2)
        ax.set_xlabel(name)
        ax.set_ylabel("success")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=8)
    elif len(swept) == 2:
        xname, yname = swept
        xs = sorted({c["physics"][xname] for c in cells})
        ys = sorted({c["physics"][yname] for c in cells})
        fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 3.6), squeeze=False)
        for ax, (variant, evals) in zip(axes[0], sorted(groups.items(), key=lambda g: label_rank(g[0]))):
            grid = np.full((len(ys), len(xs)), np.nan)
            for i, c in enumerate(cells):
                grid[ys.index(c["physics"][yname]), xs.index(c["physics"][xname])] = seeded_success(evals, i)["mean"]
            image = ax.imshow(grid, origin="lower", vmin=0, vmax=1, cmap="viridis", aspect="auto")
            for (yi, xi), v in np.ndenumerate(grid):
                ax.text(xi, yi, f"{v:.2f}", ha="center", va="center", fontsize=7, color="w" if v < 0.6 else "k")
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
            ax.set_xlabel(xname)
            if ax is axes[0][0]:  # the panels share the y axis; a label on each would run into the next panel
                ax.set_ylabel(yname)
            ax.set_title(f"{variant}", fontsize=9)
        fig.colorbar(image, ax=axes[0].tolist(), label="success")
    else:
        return None
    file = f"sweep_{index}.png"
    fig.savefig(out / file, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return file


def _describe(spec: dict) -> str:
    shifts = [f"{k}={v}" for k, v in sorted(spec.items())
              if k not in ("episodes", "seed") and v not in ((), [], None, 0, 0.0, "train", "true", 128)]
    return ", ".join(shifts) or "training distribution"


def robustness(eval_dirs, out_dir) -> dict:
    """Write robustness.{json,md,html} and the figures for a set of `adaptgrasp eval` folders."""
    evals = [load_eval(d) for d in eval_dirs]
    if not evals:
        raise ValueError("give at least one `adaptgrasp eval` folder")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    earlier = _figures_of(out / "robustness.json")
    by_spec: dict[str, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for e in evals:
        by_spec[e["spec_key"]][e["variant"]].append(e)
    sections, figures = [], []
    for index, (key, groups) in enumerate(sorted(by_spec.items())):
        spec = json.loads(key)
        any_eval = next(iter(groups.values()))[0]
        cells = any_eval["summary"]["cells"]
        section = {"spec": spec, "shift": _describe(spec), "variants": {}, "paired": []}
        for variant, members in sorted(groups.items(), key=lambda g: label_rank(g[0])):
            section["variants"][variant] = [{"physics": c["physics"], **seeded_success(members, i)}
                                            for i, c in enumerate(cells)]
        names = sorted(groups, key=label_rank)  # latent_env first: differences read "latent_env - latent"
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                section["paired"].append({"a": a, "b": b, **paired_difference(groups[a], groups[b])})
        section["by_shape"] = {variant: _pooled_shape_table(members) for variant, members in groups.items()
                               if all(m["oracle"] is not None for m in members)}
        figure = _sweep_figure(section["shift"], cells, groups, out, index) if len(cells) > 1 else None
        section["figure"] = figure
        figures += [figure] if figure else []
        sections.append(section)
    per_variant: dict[str, list[dict]] = defaultdict(list)
    for e in evals:
        per_variant[e["variant"]] += e["records"]
    failure = {v: {p: failure_modes(r, p) for p in FAILURE_PARAMETERS} for v, r in per_variant.items()}
    failure_png = _failure_figure(per_variant, out)
    result = {"evaluations": [str(e["folder"]) for e in evals], "sections": sections, "failure_modes": failure,
              "failure_figure": failure_png}
    write_json(out / "robustness.json", result)
    markdown = _markdown(sections, failure)
    write_atomic(out / "robustness.md", markdown)
    write_atomic(out / "robustness.html", _html(markdown, [failure_png, *figures]))
    for stale in earlier - {failure_png, *figures}:  # an earlier call's figures this page no longer shows
        (out / stale).unlink(missing_ok=True)
    return result


def _pooled_shape_table(members: list[dict]) -> dict:
    """evaluate.shape_table over every seed's episodes of one arm, each paired with the oracle on its own episodes."""
    def tagged(k: int, records: list[dict]) -> list[dict]:
        return [{**r, "cell": f"{k}:{r['cell']}"} for r in records]

    records = [r for k, m in enumerate(members) for r in tagged(k, m["records"])]
    oracle = [r for k, m in enumerate(members) for r in tagged(k, m["oracle"])]
    return shape_table(records, oracle)


def _figures_of(result_path: Path) -> set[str]:
    """The figure files an earlier `robustness` call wrote into this folder (named in its robustness.json)."""
    if not result_path.is_file():
        return set()
    earlier = json.loads(result_path.read_text())
    names = {s.get("figure") for s in earlier.get("sections", [])} | {earlier.get("failure_figure")}
    return {n for n in names if n and Path(n).name == n}  # bare file names only: never a path elsewhere


def _fmt(stats: dict) -> str:
    low, high = stats["ci95"]
    return f"{stats['mean']:.3f} +- {stats['std']:.3f} [{low:.3f}, {high:.3f}] (n={stats['seeds']})"


def _markdown(sections: list[dict], failure: dict) -> str:
    lines = ["# Robustness", ""]
    for s in sections:
        lines += [f"## {s['shift']}", "", "| cell | " + " | ".join(s["variants"]) + " |",
                  "|---|" + "---|" * len(s["variants"])]
        n_cells = len(next(iter(s["variants"].values())))
        for i in range(n_cells):
            physics = next(iter(s["variants"].values()))[i]["physics"] or "as sampled"
            lines.append(f"| {physics} | " + " | ".join(_fmt(s["variants"][v][i]) for v in s["variants"])
                         + " |")
        for p in s["paired"]:
            low, high = p["ci95"]
            verdict = ("A better" if low > 0 else "B better" if high < 0 else "no measured difference")
            lines.append(f"\nPaired: {p['a']} - {p['b']} = {p['difference']:+.3f} [{low:+.3f}, {high:+.3f}] over "
                         f"{p['pairs']} matched episodes ({verdict})")
        for variant, table in s.get("by_shape", {}).items():
            lines += ["", f"**Success by target shape, {variant} beside the e-aware scripted oracle on the same "
                          "episodes** (all seeds)", "", "| target | episodes | policy | oracle | gap (oracle - policy) |",
                      "|---|---|---|---|---|"]
            for key in ("all", "height", "width", "family"):
                for r in table[key]:
                    lines.append(f"| {key if key == 'all' else key + ' ' + r['bin']} | {r['episodes']} | "
                                 f"{r['success']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}] | "
                                 f"{r['oracle_success']:.3f} | {r['gap']:+.3f} [{r['gap_ci95'][0]:+.3f}, "
                                 f"{r['gap_ci95'][1]:+.3f}] |")
        lines.append("")
    lines += ["## Failure modes (outcome rates per physics bin, all evaluations pooled)", ""]
    for variant, params in sorted(failure.items(), key=lambda g: label_rank(g[0])):
        for parameter, bins in params.items():
            lines += [f"**{variant}, {parameter}**", "", "| bin | episodes | " + " | ".join(OUTCOMES) + " |",
                      "|---|---|" + "---|" * len(OUTCOMES)]
            for b in bins:
                lines.append(f"| {b['low']:.3g} - {b['high']:.3g} | {b['episodes']} | "
                             + " | ".join(f"{b['rates'][o]:.2f}" for o in OUTCOMES) + " |")
            lines.append("")
    return "\n".join(lines)


def _html(markdown: str, figures: list[str]) -> str:
    body = "\n".join(f"<img src='{html.escape(f)}' style='max-width:100%'>" for f in figures)
    return ("<!doctype html><meta charset='utf-8'><title>adaptgrasp robustness</title>"
            "<body style='font-family:sans-serif;max-width:1100px;margin:auto'>"
            f"{body}<pre style='white-space:pre-wrap'>{html.escape(markdown)}</pre></body>")

