"""One tiny end-to-end run of each command, and clear errors for bad input."""

import json

import pytest

from adaptgrasp.cli import main


def test_scripted_json_reports_failures_with_physics(capsys):
    assert main(["scripted", "--episodes", "4", "--json", "--physics", "mu_obj=0.2", "mass_scale=1.6"]) == 0
    result = json.loads(capsys.readouterr().out)
    forced = {"mu_obj": 0.2, "mass_scale": 1.6}
    assert result["episodes"] == 4 and result["forced_physics"] == forced
    # the command's numbers are the oracle's on the same seeded episodes, run through the API
    from adaptgrasp.sim.scripted import ScriptedController, run_episodes
    from adaptgrasp.sim.task import GraspLiftEnv

    records = run_episodes(GraspLiftEnv(snapshot=False), ScriptedController("fixed"), 4, 0, {"physics": forced})
    assert result["success_rate"] == sum(r["success"] for r in records) / 4
    assert [f["seed"] for f in result["failed_episodes"]] == [r["seed"] for r in records if not r["success"]]
    assert sum(result["failures"].values()) == len(result["failed_episodes"]) == round(4 * (1 - result["success_rate"]))
    for failed in result["failed_episodes"]:
        assert failed["physics"]["mu_obj"] == 0.2 and failed["failure"]


@pytest.mark.parametrize("args,message", [
    (["scripted", "--physics", "gravity=1"], "unknown physics parameter"),
    (["scripted", "--physics", "mu_obj"], "NAME=VALUE"),
    (["scripted", "--physics", "mass_scale=-2"], "mass_scale must be > 0"),
    (["scripted", "--episodes", "0"], "--episodes must be >= 1"),
    (["scripted", "--mode", "fixed", "--lift-speed", "0"], "lift_speed must lie in"),
    (["scripted", "--families", "teapot"], "object_families"),
    (["data", "grippers", "--n", "0"], "n must be"),
    (["eval", "outputs/none", "--out", "x", "--episodes", "0"], "eval.episodes"),
    (["eval", "outputs/none", "--out", "x", "--physics", "mu_obj=0.9:0.1"], "low 0.9"),
    (["eval", "outputs/none", "--out", "x"], "not a training run folder"),
    (["robustness", "outputs/none"], "not an `adaptgrasp eval` folder"),
    (["train", "--out", "x", "--total-steps", "0"], "train.total_steps"),
])
def test_bad_input_fails_before_work_with_a_named_field(args, message, capsys):
    assert main(args) == 2
    assert message in capsys.readouterr().err


def test_eval_step_names_the_steps_a_run_has(tmp_path, capsys):
    from adaptgrasp.learning.config import TrainConfig

    run = tmp_path / "run"
    (run / "policies").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(TrainConfig(variant="state").to_dict()))
    (run / "policies" / "step_200.zip").write_bytes(b"")
    assert main(["eval", str(run), "--out", str(tmp_path / "e"), "--step", "300"]) == 2
    assert "no policy at step 300; it has steps [200]" in capsys.readouterr().err
    assert not (tmp_path / "e").exists()


def test_data_commands_write_sets(tmp_path, capsys):
    assert main(["data", "objects", "--n", "12", "--out", str(tmp_path / "objects")]) == 0
    assert json.loads((tmp_path / "objects" / "manifest.json").read_text())["targets"][11]["id"]
    assert main(["data", "grippers", "--n", "5", "--out", str(tmp_path / "grippers"), "--resolution", "8"]) == 0
    assert len(json.loads((tmp_path / "grippers" / "manifest.json").read_text())["grippers"]) == 5


def test_demo_writes_table_video_and_sheet(tmp_path, capsys):
    assert main(["demo", "--episodes", "2", "--video-episodes", "1", "--sheet-episodes", "2",
                 "--out", str(tmp_path)]) == 0
    (run,) = list(tmp_path.iterdir())
    result = json.loads((run / "scripted.json").read_text())
    assert set(result["success"]) == {"nominal", "randomized", "hard_corner"}
    for name in ("episodes.mp4", "episodes.gif", "snapshots.png"):
        assert (run / name).stat().st_size > 1000
    # a second run never overwrites the first
    assert main(["demo", "--episodes", "1", "--video-episodes", "0", "--sheet-episodes", "0",
                 "--out", str(tmp_path)]) == 0
    assert len(list(tmp_path.iterdir())) == 2


@pytest.mark.parametrize("variant, e_scale", [("latent_env", 0.25), ("latent", 1.0), ("visual", 1.0), ("state", 1.0)])
def test_train_command_takes_every_variant_with_its_own_e_scale_default(variant, e_scale):
    import tyro

    from adaptgrasp.cli import Train

    config = tyro.cli(Train, args=["--out", "x", "--variant", variant]).config
    assert config.variant == variant and config.input_e_scale == e_scale and config.label == variant


def test_train_command_defaults_are_the_recommended_configuration_and_take_reward_weights_as_one_mapping():
    import tyro

    from adaptgrasp.cli import Train
    from adaptgrasp.learning.config import TrainConfig

    assert tyro.cli(Train, args=["--out", "x"]).config == TrainConfig()
    config = tyro.cli(Train, args=["--out", "x", "--reward.touch", "-0.5", "--gamma", "0.95",
                                   "--visual.image-shift", "2"]).config
    assert config.reward == {**TrainConfig().reward, "touch": -0.5} and config.visual.image_shift == 2
    task = config.task_config()
    assert task.reward_weights["touch"] == -0.5 and task.fill_discount == 0.95  # the fill follows gamma


def test_train_help_fits_on_two_screens(capsys):
    assert main(["train", "--help"]) == 0
    assert len(capsys.readouterr().out.splitlines()) <= 120


def test_train_command_refuses_e_scale_off_latent_env(capsys):
    assert main(["train", "--out", "x", "--variant", "latent", "--e-scale", "0.25"]) == 2
    assert "train.e_scale" in capsys.readouterr().err  # tyro wraps the rest of the message to the terminal
