"""`adaptgrasp report` on synthetic run folders whose numbers are known by construction."""

import csv
import json

import pytest

from adaptgrasp.evaluation.report import report
from adaptgrasp.learning.config import TrainConfig


def _run(root, name, variant, seed, outcomes, steps_per_episode=50, total=None, **options):
    run = root / name
    run.mkdir(parents=True)
    total = total or steps_per_episode * len(outcomes)
    config = TrainConfig(variant=variant, seed=seed, total_steps=total, **options)
    (run / "config.json").write_text(json.dumps(config.to_dict()))
    with (run / "episodes.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["step", "success", "return", "length", "failure"])
        for i, success in enumerate(outcomes):
            writer.writerow([(i + 1) * steps_per_episode, int(success), 10.0 * success, steps_per_episode,
                             "" if success else "no_grasp"])
    return run


def test_summary_table_numbers(tmp_path):
    # seed 0: 100 failures then 300 successes -> S(n) climbs from 0 to 1 over episodes 101-200
    a = _run(tmp_path, "a", "latent_env", 0, [0] * 100 + [1] * 300)
    # seed 1: always fails
    b = _run(tmp_path, "b", "latent_env", 1, [0] * 400)
    c = _run(tmp_path, "c", "latent", 0, [1, 0] * 200)
    result = report([a, b, c], tmp_path / "report", window=100, log_every=1000)
    runs = {(r["variant"], r["seed"]): r for r in result["runs"]}
    r0 = runs[("latent_env", 0)]
    assert r0["steps"] == 20_000
    assert r0["S_max"] == 1.0
    # S reaches 0.95 at episode 195 (95 of the last 100), i.e. step 9,750; first logged step at/after: 10,000
    assert r0["N_first_0.95"] == 10_000
    assert r0["N_0.95_W50k"] is None  # the trace is only 20k steps long
    assert r0["S_mean_last_10pct"] == 1.0
    assert r0["R_final"] == 10.0
    r1 = runs[("latent_env", 1)]
    assert r1["S_max"] == 0.0 and r1["N_first_0.95"] is None
    assert runs[("latent", 0)]["S_final_smoothed"] == pytest.approx(0.5)

    latent_env = result["variants"]["latent_env"]
    assert latent_env["seeds"] == 2
    assert latent_env["S_max"]["mean"] == 0.5 and latent_env["S_max"]["std"] == pytest.approx(0.7071, abs=1e-3)
    assert latent_env["N_first_0.95"]["reached"] == "1/2"
    for name in ("summary.md", "summary.csv", "summary.json", "learning_curves.png", "learning_curves.pdf"):
        assert (tmp_path / "report" / name).stat().st_size > 0
    table = (tmp_path / "report" / "summary.md").read_text()
    assert "Latent+Env" in table and "Latent-only" in table and "(1/2 seeds)" in table


def test_runs_with_other_input_options_are_their_own_arm(tmp_path):
    default = [_run(tmp_path, f"default{s}", "latent_env", s, [1] * 200) for s in (0, 1)]
    unscaled = _run(tmp_path, "unscaled", "latent_env", 0, [0] * 200, e_scale=1.0)
    ablation = _run(tmp_path, "ablation", "latent_env", 0, [1, 0] * 100, gamma=0.95)
    latent = _run(tmp_path, "latent", "latent", 0, [1] * 200)
    result = report([latent, *default, ablation, unscaled], tmp_path / "report", window=100, log_every=1000)
    # latent_env's arms first (its defaults, then the options' text), then latent
    assert list(result["variants"]) == ["latent_env", "latent_env (e_scale=1)", "latent_env (gamma=0.95)", "latent"]
    assert result["variants"]["latent_env"]["seeds"] == 2 and result["variants"]["latent_env"]["S_max"]["mean"] == 1
    assert result["variants"]["latent_env (e_scale=1)"]["S_max"]["mean"] == 0.0  # never averaged with the others
    assert "| Latent+Env (e_scale=1) | 1 |" in (tmp_path / "report" / "summary.md").read_text()


def test_a_run_saved_with_settings_this_version_lacks_is_refused_naming_them(tmp_path):
    run = _run(tmp_path, "old", "latent_env", 0, [1] * 200)
    saved = json.loads((run / "config.json").read_text())
    saved["p_transform"] = "linear"  # an option removed by the consolidation
    (run / "config.json").write_text(json.dumps(saved))
    with pytest.raises(ValueError, match=r"cannot read \(unknown training setting\(s\) \['p_transform'\]"):
        report([run], tmp_path / "report", window=100, log_every=1000)


def test_report_refuses_folders_that_are_not_runs(tmp_path):
    with pytest.raises(ValueError, match="not a training run"):
        report([tmp_path], tmp_path / "out")
    with pytest.raises(ValueError, match="at least one"):
        report([], tmp_path / "out")


def test_max_steps_cuts_every_run_at_an_equal_budget(tmp_path):
    # 200 failures then 200 successes: cut at 10k steps (episode 200) the run has never succeeded
    a = _run(tmp_path, "a", "latent_env", 0, [0] * 200 + [1] * 200)
    full = report([a], tmp_path / "full", window=100, log_every=1000)["runs"][0]
    cut = report([a], tmp_path / "cut", window=100, log_every=1000, max_steps=10_000)
    assert full["steps"] == 20_000 and full["S_max"] == 1.0
    assert cut["runs"][0]["steps"] == 10_000 and cut["runs"][0]["S_max"] == 0.0 and cut["max_steps"] == 10_000
    assert cut["runs"][0]["R_final"] == 0.0  # the last 100 episodes before the cut
    with pytest.raises(ValueError, match="max_steps"):
        report([a], tmp_path / "bad", max_steps=10)


def test_seed_bands_cover_only_the_steps_every_seed_logged():
    import numpy as np

    from adaptgrasp.evaluation.report import _band

    ones, twos = (np.array([0.0, 1000, 2000]), np.ones(3)), (np.array([1000.0, 2000, 3000]), np.full(3, 3.0))
    grid, mean, std = _band([ones, twos])
    assert grid[0] == 1000 and grid[-1] == 2000 and np.allclose(mean, 2.0) and np.allclose(std, 1.0)
    grid, mean, _ = _band([(np.array([1000.0]), np.array([0.5]))])  # a short run's one point still gets drawn
    assert list(grid) == [1000.0] and list(mean) == [0.5]
    assert _band([(np.array([0.0, 500]), np.ones(2)), (np.array([1000.0, 2000]), np.ones(2))]) is None  # disjoint
    assert _band([(np.zeros(0), np.zeros(0))]) is None


def test_median_time_to_threshold_counts_a_run_that_never_got_there_as_the_latest(tmp_path):
    # 50 steps per episode, W 50k = 1,000 episodes: seeds 0 and 1 sustain 0.95 after 100 and 300 failures, seed 2
    # never succeeds; the median seed of three is seed 1, whatever seed 2 would have needed
    runs = [_run(tmp_path, f"s{seed}", "latent_env", seed, [0] * lead + [1] * (1500 - lead))
            for seed, lead in ((0, 100), (1, 300), (2, 1500))]
    result = report(runs, tmp_path / "report", window=100, log_every=1000)
    n = {r["seed"]: r["N_0.95_W50k"] for r in result["runs"]}
    assert n[0] < n[1] and n[2] is None
    sustained = result["variants"]["latent_env"]["N_0.95_W50k"]
    assert sustained["reached"] == "2/3" and sustained["median"] == n[1]
    assert f"(2/3 seeds, median {n[1] / 1e6:.3f}M)" in (tmp_path / "report" / "summary.md").read_text()
    # with only one of three there, the median run never reached it
    one = report([runs[0], runs[2], _run(tmp_path, "s3", "latent_env", 3, [0] * 1500)], tmp_path / "one",
                 window=100, log_every=1000)
    assert one["variants"]["latent_env"]["N_0.95_W50k"]["reached"] == "1/3"
    assert one["variants"]["latent_env"]["N_0.95_W50k"]["median"] is None
