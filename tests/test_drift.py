"""A context that drifts within the episode: the task's physics and e follow it, the episode's state does not jump,
and the evaluation's e modes read it at every step ('true') or at the reset ('reset')."""

import json

import numpy as np
import pytest

from adaptgrasp.evaluation.evaluate import EvalSpec, drift_option, parse_drift
from adaptgrasp.learning.variants import ContextShift
from adaptgrasp.sim import physics as phys
from adaptgrasp.sim.space import SPACE_TASK
from adaptgrasp.sim.task import GraspLiftEnv


def _env():
    return GraspLiftEnv(SPACE_TASK.replace(snapshot=False))


def test_a_mass_step_changes_the_target_at_its_step_and_e_follows():
    env = _env()
    obs, info = env.reset(seed=1, options={"physics": {"mass_scale": 1.0},
                                           "drift": {"parameter": "mass_scale", "to": 4.0, "start": 3}})
    body = env.handles.target_body
    nominal = env.model.body_mass[body]
    crushing = env._crushing_force
    assert info["drift"] == {"parameter": "mass_scale", "to": 4.0, "start": 3, "ramp": 0, "from": 1.0}
    index = env.context_names.index("mass_scale")
    for step in range(5):
        qpos = env.data.qpos.copy()
        obs, *_ = env.step(np.zeros(5, np.float32))
        expected = 1.0 if step < 3 else 4.0
        assert env.model.body_mass[body] == pytest.approx(nominal * expected)
        e, _ = phys.normalize(phys.NOMINAL.replace(mass_scale=expected), SPACE_TASK.normalization_ranges)
        assert obs["e"][index] == pytest.approx(e[index], abs=1e-6)
        if step == 3:  # the model changed, the state did not jump: the gripper stays where it was commanded
            assert np.abs(env.data.qpos[:3] - qpos[:3]).max() < 0.02
    assert env._crushing_force == crushing  # the load changes, not the material
    env.close()


def test_a_gravity_ramp_moves_linearly_over_its_steps():
    env = _env()
    env.reset(seed=2, options={"physics": {"gravity_z": -9.81},
                               "drift": {"parameter": "gravity_z", "to": -1.81, "start": 2, "ramp": 3}})
    seen = []
    for _ in range(7):
        env.step(np.zeros(5, np.float32))
        seen.append(float(env.model.opt.gravity[2]))
    assert seen == pytest.approx([-9.81, -9.81, -7.81, -5.81, -3.81, -1.81, -1.81])
    env.close()


def test_bad_drift_options_are_refused_before_the_episode():
    env = _env()
    with pytest.raises(ValueError, match="drift parameter must be one of"):
        env.reset(seed=0, options={"drift": {"parameter": "crush_strength", "to": 8.0}})
    with pytest.raises(ValueError, match=r"drift start must be an integer in \[0, horizon=30\]"):
        env.reset(seed=0, options={"drift": {"parameter": "mass_scale", "to": 2.0, "start": 31}})
    with pytest.raises(ValueError, match="mass"):
        env.reset(seed=0, options={"drift": {"parameter": "mass_scale", "to": -1.0}})
    env.close()


def test_the_true_mode_follows_the_drift_and_the_reset_mode_holds_the_resets_e():
    index = SPACE_TASK.normalization_ranges.names.index("mass_scale")
    option = {"physics": {"mass_scale": 0.5}, "drift": {"parameter": "mass_scale", "to": 4.0, "start": 1}}
    seen = {}
    for mode in ("true", "reset"):
        env = ContextShift(_env(), noise=0.0, mode=mode, seed=0)
        obs, info = env.reset(seed=3, options=option)
        first = obs["e"][index]
        for _ in range(3):
            obs, _, _, _, info = env.step(np.zeros(5, np.float32))
        seen[mode] = (first, obs["e"][index], info["e_true"][index])
        env.close()
    assert seen["true"][1] == seen["true"][2] > seen["true"][0]
    assert seen["reset"][1] == seen["reset"][0] < seen["reset"][2]


def test_the_drift_argument_is_parsed_and_drawn_per_episode():
    assert parse_drift("") is None
    drift = parse_drift("mass_scale=2:5@12+3")
    assert drift == {"parameter": "mass_scale", "low": 2.0, "high": 5.0, "start": 12, "ramp": 3}
    values = {drift_option(drift, seed, SPACE_TASK.physics_ranges)["to"] for seed in range(20)}
    assert len(values) == 20 and all(2.0 <= v <= 5.0 for v in values)
    assert drift_option(drift, 4, SPACE_TASK.physics_ranges) == drift_option(drift, 4, SPACE_TASK.physics_ranges)
    for bad, message in (("mass_scale=2", "expected name=VALUE@START"), ("mass=2@3", "unknown physics parameter"),
                         ("mass_scale=2@x", "must be integers"), ("crush_strength=6@2", "cannot drift")):
        with pytest.raises(ValueError, match=message):
            EvalSpec(drift=bad)


def test_eval_records_each_episodes_drift(tmp_path, tiny_state_run):
    from adaptgrasp.evaluation.evaluate import evaluate_run

    run = tiny_state_run(tmp_path / "run", 200)
    evaluate_run(run, tmp_path / "eval", EvalSpec(episodes=2, drift="mass_scale=1.5:2@3", e_mode="reset"),
                 progress=False)
    records = [json.loads(line) for line in (tmp_path / "eval" / "episodes.jsonl").read_text().splitlines()]
    assert [r["drift"]["start"] for r in records] == [3, 3]
    assert all(1.5 <= r["drift"]["to"] <= 2.0 for r in records) and records[0]["drift"] != records[1]["drift"]
