"""Robustness analysis of evaluation records: failure-mode bins, seeded statistics, paired comparisons, the page."""

import json

import numpy as np
import pytest

from adaptgrasp.evaluation.robustness import (
    compare,
    failure_modes,
    paired_difference,
    robustness,
    seeded_success,
)
from adaptgrasp.metrics import bootstrap_ci
from adaptgrasp.sim.physics import NOMINAL


def _record(cell, seed, success, failure, **physics):
    return {"cell": cell, "cell_physics": {}, "seed": seed, "success": success, "return": 1.0, "length": 10,
            "failure": "none" if success else failure, "physics": {**NOMINAL.to_dict(), **physics},
            "e": [0.0] * 8, "e_observed": [0.0] * 8, "e_saturated": [], "object_id": "box/0", "gripper_id": 0,
            "camera": None}


def test_failure_modes_bin_outcomes_by_parameter():
    low = [_record(0, i, False, "slip", mu_obj=0.2 + 0.01 * i) for i in range(10)]
    high = [_record(0, 10 + i, True, None, mu_obj=1.0 + 0.01 * i) for i in range(10)]
    bins = failure_modes(low + high, "mu_obj", bins=2)
    assert len(bins) == 2 and [b["episodes"] for b in bins] == [10, 10]
    assert bins[0]["rates"]["slip"] == 1.0 and bins[0]["success_rate"] == 0.0
    assert bins[1]["success_rate"] == 1.0 and bins[1]["low"] >= 0.29
    with pytest.raises(ValueError, match="accepted"):
        failure_modes(low, "friction")


def test_bootstrap_interval_covers_the_true_mean_at_about_the_nominal_rate():
    rng = np.random.default_rng(1)
    true_mean, covered, trials = 0.3, 0, 300
    for t in range(trials):
        sample = rng.binomial(1, true_mean, size=60).astype(float)
        low, high = bootstrap_ci(sample, n_resamples=2000, seed=t)
        covered += low <= true_mean <= high
    assert 0.90 <= covered / trials <= 0.98, covered / trials  # nominal 0.95; the percentile bootstrap runs a bit low


def test_paired_difference_and_seeded_success():
    a = [{"records": [_record(0, i, True, None) for i in range(40)]}]
    b = [{"records": [_record(0, i, i % 2 == 0, "slip") for i in range(40)]},
         {"records": [_record(0, i, i % 4 == 0, "slip") for i in range(40)]}]
    paired = paired_difference(a, b)
    assert paired["pairs"] == 40 and paired["difference"] == pytest.approx(1 - (0.5 + 0.25) / 2)
    assert paired["ci95"][0] > 0  # A measurably better
    stats = seeded_success(b, 0)
    assert stats["mean"] == pytest.approx(0.375) and stats["seeds"] == 2 and stats["std"] > 0
    assert stats["ci95"][0] < 0.375 < stats["ci95"][1]
    with pytest.raises(ValueError, match="share no"):
        paired_difference(a, [{"records": [_record(0, 999, True, None)]}])


def _write_eval(folder, variant, seed, records, cells, train_config=None):
    """An eval folder, as `adaptgrasp eval` writes it (label and training config); train_config: the stored config
    (default: the variant's default config)."""
    from adaptgrasp.learning.config import TrainConfig

    folder.mkdir(parents=True)
    spec = {"episodes": 10, "seed": 0, "sweep": ["mu_obj=0.2,1.0"]}
    labelled = {"label": variant, "train_config": train_config or TrainConfig(variant=variant).to_dict()}
    (folder / "summary.json").write_text(json.dumps({"variant": variant, "seed": seed, "spec": spec, **labelled,
                                                     "cells": [{"physics": c} for c in cells]}))
    (folder / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))


def test_robustness_page_from_eval_folders(tmp_path):
    cells = [{"mu_obj": 0.2}, {"mu_obj": 1.0}]
    for variant, p_low in (("latent_env", 0.8), ("latent", 0.3)):
        records = [_record(c, i, bool(i < 10 * (p_low if c == 0 else 1.0)), "slip", mu_obj=cells[c]["mu_obj"])
                   for c in range(2) for i in range(10)]
        _write_eval(tmp_path / variant, variant, 0, records, cells)
    result = robustness([tmp_path / "latent_env", tmp_path / "latent"], tmp_path / "out")
    (section,) = result["sections"]
    assert section["variants"]["latent_env"][0]["mean"] == pytest.approx(0.8)
    (paired,) = section["paired"]
    assert (paired["a"], paired["b"]) == ("latent_env", "latent")
    assert paired["difference"] == pytest.approx((0.8 - 0.3) / 2)  # cell 1 ties
    for name in ("robustness.json", "robustness.md", "robustness.html", "failure_modes.png", section["figure"]):
        assert (tmp_path / "out" / name).exists(), name
    assert "failure_modes.png" in (tmp_path / "out" / "robustness.html").read_text()
    # a later page in the same folder with fewer sections removes the earlier call's figures, nothing else
    (tmp_path / "out" / "notes.txt").write_text("mine")
    single = [_record(0, i, True, None, mu_obj=0.2) for i in range(10)]
    _write_eval(tmp_path / "one_cell", "latent", 0, single, cells[:1])
    robustness([tmp_path / "one_cell"], tmp_path / "out")
    assert not (tmp_path / "out" / section["figure"]).exists()
    assert (tmp_path / "out" / "notes.txt").exists() and (tmp_path / "out" / "failure_modes.png").exists()
    with pytest.raises(ValueError, match="not an `adaptgrasp eval` folder"):
        robustness([tmp_path], tmp_path / "out2")


def test_evaluations_group_by_label_so_an_option_is_its_own_arm(tmp_path):
    from adaptgrasp.learning.config import TrainConfig

    cells = [{"mu_obj": 0.2}, {"mu_obj": 1.0}]
    folders = []
    configs = {"default": TrainConfig(), "latent": TrainConfig(variant="latent"), "unscaled": TrainConfig(e_scale=1.0),
               "unscaled_2": TrainConfig(e_scale=1.0, seed=2)}
    for name, config in configs.items():
        succeeds = name != "unscaled"
        records = [_record(c, i, succeeds, None if succeeds else "slip", mu_obj=cells[c]["mu_obj"])
                   for c in range(2) for i in range(10)]
        _write_eval(tmp_path / name, config.variant, config.seed, records, cells, train_config=config.to_dict())
        folders.append(tmp_path / name)
    (section,) = robustness(folders, tmp_path / "out")["sections"]
    assert list(section["variants"]) == ["latent_env", "latent_env (e_scale=1)", "latent"]
    assert section["variants"]["latent_env (e_scale=1)"][0]["mean"] == 0.5 and \
        section["variants"]["latent_env (e_scale=1)"][0]["seeds"] == 2  # two seeds of one arm
    pairs = {(p["a"], p["b"]): p["difference"] for p in section["paired"]}
    assert pairs[("latent_env", "latent_env (e_scale=1)")] == pytest.approx(0.5)
    assert pairs[("latent_env", "latent")] == pytest.approx(0.0)
    (tmp_path / "bare").mkdir()  # an evaluation that stored no training config cannot be placed in an arm
    summary = json.loads((tmp_path / "default" / "summary.json").read_text())
    del summary["train_config"]
    (tmp_path / "bare" / "summary.json").write_text(json.dumps(summary))
    (tmp_path / "bare" / "episodes.jsonl").write_text((tmp_path / "default" / "episodes.jsonl").read_text())
    with pytest.raises(ValueError, match="stores no training config"):
        robustness([tmp_path / "bare"], tmp_path / "out2")


def test_arm_label_comes_from_the_run_config_when_the_run_is_present(tmp_path):
    from adaptgrasp.learning.config import TrainConfig

    cells = [{"mu_obj": 0.2}, {"mu_obj": 1.0}]
    records = [_record(c, i, True, None, mu_obj=cells[c]["mu_obj"]) for c in range(2) for i in range(10)]
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(TrainConfig(variant="latent_env", e_scale=1.0).to_dict()))
    for name, run_path in (("present", run), ("gone", tmp_path / "missing_run")):
        _write_eval(tmp_path / name, "latent_env", 0, records, cells)  # both store the (stale) label "latent_env"
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        (tmp_path / name / "summary.json").write_text(json.dumps({**summary, "run": str(run_path)}))
    (section,) = robustness([tmp_path / "present", tmp_path / "gone"], tmp_path / "out")["sections"]
    assert set(section["variants"]) == {"latent_env (e_scale=1)", "latent_env"}


def test_one_run_evaluated_at_two_pinned_steps_is_two_arms(tmp_path):
    cells = [{"mu_obj": 0.2}, {"mu_obj": 1.0}]
    folders = []
    for name, pinned, succeeds in (("at40k", 40_000, False), ("at100k", 100_000, True), ("newest", None, True),
                                   ("at12345", 12_345, True)):
        records = [_record(c, i, succeeds, None if succeeds else "slip", mu_obj=cells[c]["mu_obj"])
                   for c in range(2) for i in range(10)]
        _write_eval(tmp_path / name, "visual", 0, records, cells)
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        (tmp_path / name / "summary.json").write_text(json.dumps({**summary, "pinned_step": pinned}))
        folders.append(tmp_path / name)
    (section,) = robustness(folders, tmp_path / "out")["sections"]
    assert set(section["variants"]) == {"visual @40k", "visual @100k", "visual", "visual @12345"}
    assert section["variants"]["visual @40k"][0]["mean"] == 0.0
    assert section["variants"]["visual @100k"][0]["mean"] == 1.0


def test_report_command_gains_the_robustness_section(tmp_path, capsys):
    from adaptgrasp.cli import main

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"variant": "latent_env", "seed": 0, "total_steps": 5000}))
    (run / "episodes.csv").write_text("step,success,return,length,failure\n"
                                      + "".join(f"{50 * (i + 1)},1,10.0,50,\n" for i in range(100)))
    cells = [{"mu_obj": 0.2}, {"mu_obj": 1.0}]
    _write_eval(tmp_path / "eval", "latent_env", 0, [_record(c, i, True, None, **cells[c]) for c in range(2)
                                                     for i in range(5)], cells)
    out = tmp_path / "report"
    assert main(["report", str(run), "--out", str(out), "--evals", str(tmp_path / "eval")]) == 0
    assert (out / "summary.md").exists() and (out / "robustness" / "robustness.html").exists()
    assert main(["report", str(run), "--out", str(out), "--evals", str(tmp_path)]) == 2
    assert "not an `adaptgrasp eval` folder" in capsys.readouterr().err


def test_compare_two_shifts_of_the_same_episodes(tmp_path):
    """One policy, true e against a wrong e: episodes that slow down show as a positive length difference."""
    told = [{**_record(0, i, i % 5 != 0, "slip"), "length": 30} for i in range(20)]
    true = [{**_record(0, i, True, None), "length": 20} for i in range(20)]
    _write_eval(tmp_path / "told", "latent_env", 0, told, [{}])
    _write_eval(tmp_path / "true", "latent_env", 0, true, [{}])
    result = compare([tmp_path / "told"], [tmp_path / "true"])
    assert result["length"]["difference"] == pytest.approx(10.0) and result["length"]["ci95"] == [10.0, 10.0]
    assert result["success"]["difference"] == pytest.approx(-0.2) and result["success"]["ci95"][1] < 0
    assert result["success"]["pairs"] == 20
    with pytest.raises(ValueError, match="metric"):
        paired_difference([], [], "speed")
    from adaptgrasp.cli import main

    assert main(["compare", str(tmp_path / "told"), "--b", str(tmp_path / "true")]) == 0
    assert main(["compare", str(tmp_path / "nothing"), "--b", str(tmp_path / "true")]) == 2


def test_an_older_evaluation_groups_with_a_newer_one_of_the_same_shift(tmp_path):
    """A field added to EvalSpec later (e.g. e_claim) counts as its default in older summaries."""
    cells = [{"mu_obj": 0.2}, {"mu_obj": 1.0}]
    records = [_record(c, i, True, None, mu_obj=cells[c]["mu_obj"]) for c in range(2) for i in range(10)]
    _write_eval(tmp_path / "old", "latent", 0, records, cells)
    _write_eval(tmp_path / "new", "latent", 1, records, cells)
    summary = json.loads((tmp_path / "new" / "summary.json").read_text())
    summary["spec"]["e_claim"] = []
    (tmp_path / "new" / "summary.json").write_text(json.dumps(summary))
    (section,) = robustness([tmp_path / "old", tmp_path / "new"], tmp_path / "out")["sections"]
    assert section["variants"]["latent"][0]["seeds"] == 2
