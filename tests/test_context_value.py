"""`adaptgrasp bench context`: the value of knowing e, its blind search, and the controllers it compares."""

import json

import numpy as np
import pytest

from adaptgrasp.sim import context_value, physics
from adaptgrasp.sim.context_value import ControlFamily, value_of_context
from adaptgrasp.sim.scripted import ScriptedController, ScriptedSettings
from adaptgrasp.sim.task import GraspLiftEnv

TASK = "adaptgrasp/GraspLift-v0"


def _fixed(speed):
    return ScriptedController("fixed", ScriptedSettings(lift_speed=speed))


def test_the_blind_search_finds_the_setting_known_to_be_best_and_a_blind_aware_controller_is_worth_nothing(
        monkeypatch):
    # a lift at 0.05 of full speed cannot rise 8 cm within the horizon: the search must pick the full-speed lift;
    # and an "aware" controller that ignores e is, by construction, worth exactly nothing over it
    family = ControlFamily(knobs=("lift_speed",), grid=((0.05,), (1.0,)), aware=lambda blind_entries=(): _fixed(1.0),
                           blind=_fixed, reactive=lambda: _fixed(1.0))
    monkeypatch.setitem(context_value.FAMILIES, TASK, family)
    result = value_of_context(TASK, episodes=6, search_episodes=4, grid_episodes=1, progress=False)
    assert result["blind_setting"] == {"lift_speed": 1.0}
    assert result["blind_search"]["0.05"] == 0.0 < result["blind_search"]["1.0"]
    assert result["value_of_context"] == 0.0 and result["value_of_context_ci"] == [0.0, 0.0]
    assert result["aware_success"] == result["blind_success"] == result["reactive_success"]
    assert all(v["value"] == 0.0 for v in result["per_parameter_value"].values())
    # the grid: every combination of the low, middle and high end of gravity, object friction and mass scale
    ranges = physics.PAPER_RANGES.bounds
    assert len(result["cells"]) == 27
    assert {c["gravity_z"] for c in result["cells"]} == {ranges["gravity_z"][0], -9.0, ranges["gravity_z"][1]}
    assert result["aware_min_cell"] == min(c["aware"] for c in result["cells"])


def test_the_value_is_the_paired_success_difference_on_the_same_episodes(monkeypatch):
    # aware = the full-speed lift, blind forced to the hopeless 0.05: every aware success is the value
    family = ControlFamily(knobs=("lift_speed",), grid=((0.05,),), aware=lambda blind_entries=(): _fixed(1.0),
                           blind=_fixed,
                           reactive=lambda: _fixed(0.05))
    monkeypatch.setitem(context_value.FAMILIES, TASK, family)
    result = value_of_context(TASK, episodes=6, search_episodes=2, grid_episodes=1, progress=False)
    assert result["blind_success"] == 0.0 and result["value_of_context"] == result["aware_success"] > 0
    low, high = result["value_of_context_ci"]
    assert low <= result["value_of_context"] <= high
    assert result["reactive_recovers"] == 0.0


def test_bad_input_is_refused_before_any_episode():
    with pytest.raises(ValueError, match=r"task must be one of \['adaptgrasp/GraspLift-v0', 'adaptgrasp/GraspLiftSp"):
        value_of_context("adaptgrasp/Nope-v0")
    with pytest.raises(ValueError, match="episodes must be an integer >= 2"):
        value_of_context(TASK, episodes=1)


def test_blind_entries_read_as_the_middle_of_their_range():
    """The per-parameter value tells the aware oracle 0 for one entry: its lift speed is then the one of the
    episode's physics with that parameter at its range's middle."""
    env = GraspLiftEnv(snapshot=False)
    env.reset(seed=3, options={"physics": {"mu_obj": 0.2, "mass_scale": 1.6, "gravity_z": -11.0}})
    told, blind_mu = ScriptedController("adaptive"), ScriptedController("adaptive", blind_entries=("mu_obj",))
    middle = ScriptedController("adaptive")
    env_mid = GraspLiftEnv(snapshot=False)
    env_mid.reset(seed=3, options={"physics": {"mu_obj": 0.7, "mass_scale": 1.6, "gravity_z": -11.0}})
    assert told.lift_speed_for(env) < blind_mu.lift_speed_for(env)  # told it is slippery, it lifts slower
    assert blind_mu.lift_speed_for(env) == pytest.approx(middle.lift_speed_for(env_mid))
    with pytest.raises(ValueError, match="blind_entries: unknown physics parameter"):
        ScriptedController("adaptive", blind_entries=("friction",))
    env.close()
    env_mid.close()


def test_denormalize_inverts_normalize_on_linear_and_log_scales():
    ranges = physics.PAPER_RANGES.with_bounds(gravity_z=(-9.81, -0.1))
    ranges = physics.PhysicsRanges(bounds=ranges.bounds, transform={"gravity_z": "log"})
    params = physics.NOMINAL.replace(mu_obj=0.33, gravity_z=-1.62, mass_scale=1.4)
    e, _ = physics.normalize(params, ranges)
    back = physics.denormalize(e, ranges)
    assert np.allclose(back.as_array(), params.as_array(), rtol=1e-5)
    assert physics.denormalize(np.zeros(8), ranges).gravity_z == pytest.approx(-np.sqrt(9.81 * 0.1))


def test_the_reactive_oracle_speeds_up_while_the_object_follows_and_slows_down_once_it_lags():
    """Blind to e, it senses: on easy physics it ramps up to full speed; on a slippery, heavy, high-gravity episode
    (seed 11 of the hard corner, where the fixed full-speed lift slips too) it sees the object lag the jaws and
    drops to its slowest lift for good."""
    from adaptgrasp.sim.scripted import MIN_LIFT_SPEED

    def lift(seed, forced):
        env = GraspLiftEnv(snapshot=False)
        controller = ScriptedController("reactive")
        env.reset(seed=seed, options={"physics": forced})
        controller.reset(env)
        speeds, done = [], False
        while not done:
            action = controller.act(env)
            if controller._phase == "lift":
                speeds.append(controller._lift_speed)
            *_, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        env.close()
        return speeds, controller._slipped

    easy = {"mu_obj": 1.2, "mu_gripper": 2.0, "mass_scale": 0.6, "gravity_z": -7.0}
    for seed in range(3):
        speeds, slipped = lift(seed, easy)
        assert speeds[0] == MIN_LIFT_SPEED and speeds[-1] == 1.0 and not slipped
        assert all(b >= a for a, b in zip(speeds, speeds[1:]))  # only ever faster
    hard = {"mu_obj": 0.2, "mu_gripper": 0.6, "mass_scale": 1.6, "gravity_z": -11.0}
    speeds, slipped = lift(11, hard)
    assert slipped and speeds[-1] == MIN_LIFT_SPEED and max(speeds) > MIN_LIFT_SPEED


def test_bench_context_command_prints_and_writes_its_json(tmp_path, capsys, monkeypatch):
    from adaptgrasp.cli import main

    calls = []
    monkeypatch.setattr(context_value, "value_of_context",
                        lambda *args, **kwargs: calls.append((args, kwargs)) or {"task": args[0], "value_of_context": 0.0})
    out = tmp_path / "context.json"
    assert main(["bench", "context", "--episodes", "10", "--search-episodes", "3", "--grid-episodes", "2", "--json",
                 "--out", str(out)]) == 0
    assert calls[0][0] == (TASK, 10, 3, 2)
    saved = json.loads(out.read_text())
    assert saved == json.loads(capsys.readouterr().out) and saved["command"].startswith("adaptgrasp bench context")
    assert "machine" in saved


def test_the_space_family_searches_its_three_knobs_and_values_all_nine_entries():
    result = value_of_context("adaptgrasp/GraspLiftSpace-v1", episodes=2, search_episodes=1, grid_episodes=1,
                              progress=False)
    assert set(result["blind_setting"]) == {"squeeze", "lift_speed", "close_speed"}
    assert len(result["blind_search"]) == 44
    assert list(result["per_parameter_value"]) == [*physics.PARAM_NAMES, "crush_strength"]
    # the grid's middle of gravity is the middle of its log scale
    assert sorted({c["gravity_z"] for c in result["cells"]}) == pytest.approx([-9.81, -np.sqrt(9.81 * 0.1), -0.1])
