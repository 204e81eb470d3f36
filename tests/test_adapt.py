"""latent_hist and its adaptation module (RMA's phase 2): the history's alignment, the module's save/load, both
phases end to end, and the estimated-e evaluation."""

import json

import numpy as np
import pytest
import torch

from adaptgrasp.learning.adapt import (
    AdaptationModule,
    AdaptConfig,
    EstimatedContext,
    History,
    ModuleConfig,
    adapt,
    step_features,
    step_size,
)
from adaptgrasp.learning.config import TaskOptions, TrainConfig
from adaptgrasp.learning.variants import make_variant_env
from adaptgrasp.sim.space import SPACE_TASK
from adaptgrasp.sim.task import GraspLiftEnv

SPACE = "adaptgrasp/GraspLiftSpace-v1"


@pytest.fixture(scope="module")
def space_grammar(tmp_path_factory):
    """Untrained, seeded encoders that read the space task's 9 entries of e (API tests only)."""
    from adaptgrasp.grammar.encoder import GrammarEncoder
    from adaptgrasp.grammar.fusion import FusionAutoencoder, FusionConfig

    root = tmp_path_factory.mktemp("space_grammar")
    for variant, inject in (("latent_env", True), ("latent", False)):
        torch.manual_seed(0)
        GrammarEncoder(fusion=FusionAutoencoder(FusionConfig(inject_env=inject, d_e=9))).save(
            root / "artifacts" / variant)
    return root


def test_the_window_holds_the_last_steps_oldest_first_zero_before_the_episode():
    history = History(step_size=2, length=3)
    first = history.push(np.array([1.0, 1.0], np.float32))
    assert first.tolist() == [0, 0, 0, 0, 1, 1]
    history.push(np.array([2.0, 1.0], np.float32))
    history.push(np.array([3.0, 1.0], np.float32))
    assert history.push(np.array([4.0, 1.0], np.float32)).tolist() == [2, 1, 3, 1, 4, 1]
    history.clear()
    assert history.push(np.array([5.0, 1.0], np.float32)).tolist() == [0, 0, 0, 0, 5, 1]


def test_the_estimate_at_step_t_reads_no_later_step():
    """Two episodes from the same seed share their first 6 actions, then differ: every window (and so every estimate)
    up to step 6 is identical, the next one is not. The window at t ends with step t's own features."""
    env = GraspLiftEnv(SPACE_TASK.replace(force_sensing=True, snapshot=False))
    size = step_size(env)
    windows = []
    for tail in (-1.0, 1.0):
        wrapper = EstimatedContext(env, None, record=True)
        obs, _ = wrapper.reset(seed=3)
        assert np.allclose(wrapper.collected[0][0][-size:], step_features(obs, np.zeros(5)))
        for t in range(8):  # closing on nothing ends the episode (`missed`) from the 9th step
            action = np.full(5, 0.3 if t < 6 else tail, np.float32)
            obs, *_ = wrapper.step(action)
            assert np.allclose(wrapper.collected[-1][0][-size:], step_features(obs, action))
        windows.append([w for w, _ in wrapper.collected])
    for t in range(7):  # the reset and steps 1..6
        assert np.array_equal(windows[0][t], windows[1][t])
    assert not np.array_equal(windows[0][7], windows[1][7])
    env.close()


def test_the_policy_sees_the_estimate_and_the_info_keeps_the_true_e(space_grammar):
    torch.manual_seed(1)
    holder = {}

    def inner(env):
        module = AdaptationModule(ModuleConfig(step_size=step_size(env), d_e=9))
        holder["wrapper"] = EstimatedContext(env, module)
        return holder["wrapper"]

    env = make_variant_env("latent_hist", SPACE_TASK, grammar_dir=str(space_grammar), inner=inner)
    obs, info = env.reset(seed=4)
    assert obs.shape == (32 + 8 + 9,)
    assert np.allclose(obs[-9:], info["e_estimate"]) and not np.allclose(info["e_estimate"], info["e_true"])
    obs, _, _, _, info = env.step(np.zeros(5, np.float32))
    assert np.allclose(obs[-9:], info["e_estimate"])
    env.close()


def test_the_module_saves_and_loads_to_the_same_estimates(tmp_path):
    torch.manual_seed(2)
    module = AdaptationModule(ModuleConfig(step_size=7, d_e=3, history=4, width=16))
    module.save(tmp_path / "m")
    loaded = AdaptationModule.load(tmp_path / "m")
    window = np.random.default_rng(0).normal(size=28).astype(np.float32)
    assert loaded.config == module.config
    assert np.array_equal(loaded.estimate(window), module.estimate(window))
    with pytest.raises(ValueError, match="no adaptation module"):
        AdaptationModule.load(tmp_path / "missing")


def test_both_phases_run_end_to_end_and_eval_reads_the_estimate(tmp_path, space_grammar):
    from adaptgrasp.evaluation.evaluate import EvalSpec, evaluate_run
    from adaptgrasp.learning.train import train

    run = tmp_path / "run"
    train(run, TrainConfig(variant="latent_hist", total_steps=300, n_envs=2, gradient_steps=1, learning_starts=100,
                           batch_size=32, buffer_size=1_000, net_arch=(16, 16), eval_every=200, eval_episodes=1,
                           checkpoint_every=200, demo_episodes=0, grammar=str(space_grammar),
                           task=TaskOptions(id=SPACE)), progress=False)
    config = AdaptConfig(iterations=2, episodes=3, epochs=2, validation_episodes=2)
    result = adapt(run, config, progress=False)
    assert [i["acted_on"] for i in result["iterations"]] == ["true e", "estimate"]
    assert result["iterations"][1]["samples"] > result["iterations"][0]["samples"]  # DAgger keeps every iteration
    curve = result["validation"]["error_by_step"]
    assert curve["step"][0] == 0 and len(curve["crush_strength"]) == len(curve["step"])
    assert (run / "adaptation" / "estimate_error.png").exists() and not (run / "adaptation" / "data.npz").exists()
    with pytest.raises(ValueError, match="already holds a finished adaptation module"):
        adapt(run, config, progress=False)

    from adaptgrasp.evaluation.report import report

    reported = report([run], tmp_path / "report", log_every=100)
    assert reported["adaptation"][0]["success_on_estimate"] == result["validation"]["success_on_estimate"]
    assert "## Adaptation without e" in (tmp_path / "report" / "summary.md").read_text()
    assert (tmp_path / "report" / "estimate_error.png").exists()

    summary = evaluate_run(run, tmp_path / "eval", EvalSpec(episodes=2, e_mode="estimated"), progress=False)
    records = [json.loads(line) for line in (tmp_path / "eval" / "episodes.jsonl").read_text().splitlines()]
    assert summary["episodes"] == 2
    assert all(r["e_observed"] != r["e"] for r in records)  # the policy saw the estimate, not the true e


def test_adapt_and_estimated_eval_refuse_a_run_of_another_variant(tmp_path, tiny_state_run):
    from adaptgrasp.evaluation.evaluate import EvalSpec, evaluate_run

    run = tiny_state_run(tmp_path / "state", 200)
    with pytest.raises(ValueError, match="phase 2 needs a latent_hist run"):
        adapt(run, AdaptConfig(), progress=False)
    with pytest.raises(ValueError, match="e_mode 'estimated' needs a latent_hist run"):
        evaluate_run(run, tmp_path / "eval", EvalSpec(episodes=1, e_mode="estimated"), progress=False)
    with pytest.raises(ValueError, match="e_noise applies to a given e"):
        EvalSpec(e_mode="estimated", e_noise=0.1)


def test_latent_window_reads_z0_p_and_the_history_window_and_no_e(space_grammar):
    """The end-to-end baseline: the same window the module reads, in the observation, and no e anywhere."""
    env = make_variant_env("latent_window", SPACE_TASK, grammar_dir=str(space_grammar))
    size = step_size(env)
    obs, _ = env.reset(seed=5)
    assert obs.shape == (32 + 8 + 20 * size,) and size == 8 + 8 + 5 + 1
    assert np.all(obs[40:-size] == 0) and obs[-1] == 1.0  # before the first step the window is padding
    action = np.full(5, 0.5, np.float32)
    obs, *_ = env.step(action)
    assert np.allclose(obs[-size:][16:21], action) and np.allclose(obs[-2 * size:-size][-1], 1.0)
    env.close()


def test_latent_window_trains(tmp_path, space_grammar):
    from adaptgrasp.learning.train import train

    summary = train(tmp_path / "run", TrainConfig(
        variant="latent_window", total_steps=200, n_envs=2, gradient_steps=1, learning_starts=100, batch_size=32,
        buffer_size=1_000, net_arch=(16, 16), eval_every=200, eval_episodes=1, checkpoint_every=200, demo_episodes=0,
        grammar=str(space_grammar), task=TaskOptions(id=SPACE)), progress=False)
    assert summary["steps"] == 200 and summary["variant"] == "latent_window"
