"""`adaptgrasp reproduce --preset smoke`: every stage end to end, then a rerun that finds everything done."""

import json
from pathlib import Path

import pytest

from adaptgrasp.cli import main
from adaptgrasp.learning.config import TrainConfig
from adaptgrasp.reproduce import plan


def test_plan_validates_its_inputs(tmp_path):
    with pytest.raises(ValueError, match="preset must be one of"):
        plan("huge", tmp_path)
    with pytest.raises(ValueError, match="variants"):
        plan("smoke", tmp_path, variants=("pixels",))
    runs = plan("default", tmp_path)["runs"]
    assert {(c.variant, c.seed) for _, c in runs} == {(v, s) for v in ("latent_env", "latent") for s in (0, 1, 2)}
    assert {c.variant for _, c in plan("default", tmp_path, variants=("visual",))["runs"]} == {"visual"}
    assert plan("paper", tmp_path)["runs"][0][1].total_steps == 10_000_000
    # the main job trains the recommended configuration: train's defaults, nothing on top
    assert all(c == TrainConfig(variant=c.variant, seed=c.seed, total_steps=300_000, grammar=str(tmp_path / "grammar"))
               for _, c in runs)
    assert {c.label for _, c in runs} == {"latent_env", "latent"}
    with pytest.raises(ValueError, match="preset must be one of"):
        plan("targets-x1", tmp_path)  # folded into the defaults


def test_reproduce_smoke_end_to_end(tmp_path, capsys):
    out = tmp_path / "smoke"
    assert main(["reproduce", "--preset", "smoke", "--out", str(out)]) == 0
    report = out / "report"
    for name in ("summary.md", "summary.csv", "summary.json", "learning_curves.png", "learning_curves.pdf"):
        assert (report / name).stat().st_size > 0, name
    summary = json.loads((report / "summary.json").read_text())
    # one arm per variant, each labelled with the smoke preset's small settings (never averaged with default runs)
    assert sorted(label.split(" ")[0] for label in summary["variants"]) == ["latent", "latent_env", "state", "visual"]
    assert all("net_arch=[64, 64]" in label for label in summary["variants"])
    assert all(r["steps"] == 1200 for r in summary["runs"])
    assert summary["log_every_steps"] == 100  # the smoke preset's short runs still draw curves, not single points
    assert "Latent+Env" in capsys.readouterr().out

    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("model.zip")}
    assert main(["reproduce", "--preset", "smoke", "--out", str(out)]) == 0  # finished runs are not retrained
    assert {p: p.stat().st_mtime_ns for p in out.rglob("model.zip")} == stamps


def test_parallel_training_reports_a_failed_run_with_its_log(tmp_path):
    from adaptgrasp.reproduce import _train_parallel, reproduce

    with pytest.raises(ValueError, match="parallel must lie in"):
        reproduce("smoke", tmp_path / "x", parallel=0)
    broken = TrainConfig(variant="latent", total_steps=100, grammar=str(tmp_path / "no_grammar"))
    with pytest.raises(RuntimeError, match="latent_seed0.log"):
        _train_parallel([(tmp_path / "runs" / "latent_seed0", broken)], parallel=2, progress=False)
    assert "grammar fit" in (tmp_path / "runs" / "latent_seed0.log").read_text()  # the child's error is kept


def test_visual_runs_are_launched_first():
    from adaptgrasp.reproduce import launch_order

    jobs = [(Path(f"{v}_{s}"), TrainConfig(variant=v, seed=s))
            for v, s in (("latent_env", 0), ("latent", 0), ("visual", 0), ("state", 0), ("visual", 1))]
    assert [str(run) for run, _ in launch_order(jobs)] == ["visual_0", "visual_1", "latent_env_0", "latent_0",
                                                           "state_0"]


def test_a_run_saved_under_other_settings_is_refused_before_any_work(tmp_path):
    """A finished run of an earlier version of a preset would otherwise be skipped as done and reported under the
    preset's new label."""
    import dataclasses

    from adaptgrasp.reproduce import _check_saved_runs, reproduce

    out = tmp_path / "main"
    run, config = plan("default", out)["runs"][0]
    older = dataclasses.replace(config, reward={**config.reward, "lift_speed": 0.0})
    assert older.differences(config) == ["reward.lift_speed"]
    assert config.differences(dataclasses.replace(config, total_steps=400_000)) == []  # extending a run is fine
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(older.to_dict()))
    with pytest.raises(ValueError, match=r"latent_env_seed0 holds a run .*reward\.lift_speed"):
        reproduce("default", out)
    assert not (out / "grammar").exists()  # refused before the grammar fit started
    (run / "config.json").write_text(json.dumps(config.to_dict()))  # the preset's own settings pass the check
    _check_saved_runs(plan("default", out)["runs"], "default")




def test_the_everyday_preset_trains_and_fits_on_the_everyday_families(tmp_path):
    from adaptgrasp.sim.objects import EVERYDAY_FAMILIES

    work = plan("everyday", tmp_path)
    assert work["fit"].data.families == EVERYDAY_FAMILIES
    assert all(c.task_config().object_families == EVERYDAY_FAMILIES for _, c in work["runs"])
    assert [c.variant for _, c in work["runs"]] == ["latent_env"] * 3 + ["latent"] * 3


def test_threads_cap_each_run_and_are_checked_before_any_work(tmp_path, monkeypatch):
    from adaptgrasp.learning import train as train_module
    from adaptgrasp.reproduce import reproduce, run_threads

    with pytest.raises(ValueError, match=r"threads must lie in \[1, 64\], got 0"):
        reproduce("smoke", tmp_path / "x", threads=0)
    assert not (tmp_path / "x").exists()
    monkeypatch.setattr("os.cpu_count", lambda: 4)
    assert [run_threads(p, None) for p in (1, 2, 3, 8)] == [4, 2, 1, 1]  # the cores shared out, at least one
    assert run_threads(parallel=2, threads=1) == 1  # an explicit cap wins

    seen = []

    class Stop(Exception):
        pass

    def fake_train(run, config, resume=False, progress=True, threads=2):
        seen.append(threads)
        raise Stop

    monkeypatch.setattr(train_module, "train", fake_train)
    with pytest.raises(Stop):  # the state variant needs no grammar, so training is the first work
        reproduce("smoke", tmp_path / "y", variants=["state"], parallel=1, threads=1, progress=False)
    assert seen == [1]
