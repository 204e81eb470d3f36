"""Every stage on either registered task: `--task` reaches the environment, the grammar data, the variants, the
oracle demonstrations and the reproduce preset; GraspLift-v0's configurations stay exactly what they were."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from adaptgrasp.grammar.dataset import DatasetConfig
from adaptgrasp.learning.config import TaskOptions, TrainConfig
from adaptgrasp.learning.variants import (
    StateObservation,
    make_variant_env,
    variant_task_config,
)
from adaptgrasp.sim.space import SPACE_TASK
from adaptgrasp.sim.tasks import GRASPLIFT, SPACE, TASK_IDS, task_config


def test_task_ids_give_what_gym_make_gives_and_unknown_ids_are_named():
    for task_id in TASK_IDS:
        env = gym.make(task_id)
        assert env.unwrapped.config == task_config(task_id)
        env.close()
    with pytest.raises(ValueError, match=r"train.task.id must be one of .*GraspLiftSpace-v0"):
        TrainConfig(task=TaskOptions(id="adaptgrasp/Grasp-v9"))
    with pytest.raises(ValueError, match="dataset.task must be one of"):
        DatasetConfig(task="space")


def test_a_space_run_trains_on_the_space_task_with_its_options():
    config = TrainConfig(gamma=0.95, reward={"touch": 0.0}, task=TaskOptions(id=SPACE))
    task = config.task_config()
    assert task == SPACE_TASK.replace(fill_discount=0.95, reward_weights=config.reward)
    assert TrainConfig().task_config() == task_config(GRASPLIFT)  # the default task is unchanged
    assert "task.id=GraspLiftSpace-v1" in config.label  # never averaged with GraspLift-v0's runs


def test_dataset_config_of_grasplift_keeps_its_saved_form():
    """Sets written before the task field existed must still be accepted (the fit compares configurations)."""
    assert "task" not in DatasetConfig().to_dict()
    assert DatasetConfig(task=SPACE).to_dict()["task"] == SPACE


def test_state_blind_is_state_without_e_on_either_task():
    for task_id, n_e in ((GRASPLIFT, 8), (SPACE, 9)):
        base = TrainConfig(task=TaskOptions(id=task_id)).task_config()
        state = make_variant_env("state", base)
        blind = make_variant_env("state_blind", base)
        assert state.observation_space.shape == (StateObservation.SIZE - 8 + n_e + 3,)
        assert blind.observation_space.shape == (StateObservation.SIZE - 8 + 3,)
        s, info = state.reset(seed=4)
        b, _ = blind.reset(seed=4)
        e = slice(StateObservation.E_START, StateObservation.E_START + n_e)
        assert np.allclose(s[e], info["e"])
        assert np.allclose(np.delete(s, np.arange(e.start, e.stop)), b)
        assert variant_task_config("state_blind", base).proprioception
        state.close(), blind.close()


def test_a_latent_variant_refuses_a_grammar_fit_on_another_task(grammar_dir):
    with pytest.raises(ValueError, match=r"context e of 8 entries and this task's has 9.*grammar fit --task"):
        make_variant_env("latent_env", SPACE_TASK, grammar_dir=str(grammar_dir))


def test_a_grammar_of_the_space_task_reads_its_9_entries(tmp_path):
    from adaptgrasp.grammar.encoder import GrammarEncoder
    from adaptgrasp.grammar.fusion import FusionAutoencoder, FusionConfig

    torch.manual_seed(0)
    GrammarEncoder(fusion=FusionAutoencoder(FusionConfig(d_e=9))).save(tmp_path / "artifacts" / "latent_env")
    env = make_variant_env("latent_env", SPACE_TASK, grammar_dir=str(tmp_path))
    obs, info = env.reset(seed=2)
    assert obs.shape == (32 + 8 + 9,) and np.allclose(obs[-9:], info["e"])
    env.close()


def test_space_demonstrations_come_from_the_space_oracle():
    """The replay buffer's oracle episodes on the space task command the squeeze (a 5th action entry) and lift."""
    from adaptgrasp.learning.demos import scripted_transitions

    env = make_variant_env("state", SPACE_TASK.replace(randomize_physics=False))
    transitions = scripted_transitions(env, 2, seed=3)
    assert all(t["action"].shape == (5,) for t in transitions)
    first_end = next(t for t in transitions if t["terminated"] or t["truncated"])
    assert first_end["success"]  # the clean (noise-free) episode at nominal physics
    env.close()


def test_the_space_preset_trains_and_fits_on_the_space_task(tmp_path):
    from adaptgrasp.reproduce import plan

    work = plan("space", tmp_path)
    assert work["fit"].data.task == SPACE
    assert {c.variant for _, c in work["runs"]} == {"latent_env", "latent", "latent_hist", "latent_window", "state",
                                                   "state_blind"}
    assert all(c.task.id == SPACE and c.total_steps == 300_000 for _, c in work["runs"]) and len(work["runs"]) == 18
    assert all(c.task_config().reward_weights["lift_speed"] == 0.0 for _, c in work["runs"])
    assert plan("default", tmp_path)["fit"].data == DatasetConfig()  # GraspLift-v0's fit is unchanged


def test_scripted_runs_the_space_controller_on_the_space_task(capsys):
    import json

    from adaptgrasp.cli import main

    assert main(["scripted", "--task", SPACE, "--mode", "adaptive", "--episodes", "2", "--nominal", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["task"] == SPACE and result["success_rate"] == 1.0  # nominal physics: the band is wide
