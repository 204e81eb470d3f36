"""BatchedSubprocVecEnv: several environments per worker behind SB3's VecEnv interface."""

import numpy as np
import pytest

from adaptgrasp.sim.task import GraspLiftEnv
from adaptgrasp.sim.vector import BatchedSubprocVecEnv


@pytest.fixture(scope="module")
def pair():
    a = BatchedSubprocVecEnv(2, 2, snapshot=False, horizon=8)
    b = BatchedSubprocVecEnv(2, 2, snapshot=False, horizon=8)
    yield a, b
    a.close()
    b.close()


def test_seeded_runs_are_reproducible_and_match_plain_envs(pair):
    a, b = pair
    assert a.seed(5) == [5, 6, 7, 8] and b.seed(5) == [5, 6, 7, 8]
    obs_a, obs_b = a.reset(), b.reset()
    plain = GraspLiftEnv(snapshot=False, horizon=8)
    for i in range(4):
        np.testing.assert_array_equal(obs_a["p"][i], plain.reset(seed=5 + i)[0]["p"])
    plain.close()
    np.testing.assert_array_equal(obs_a["p"], obs_b["p"])
    assert len({tuple(p) for p in obs_a["p"].round(6)}) == 4  # the sub-environments differ
    actions = np.random.default_rng(0).uniform(-1, 1, (12, 4, 4))
    for action in actions:
        (oa, ra, da, ia), (ob, rb, db, ib) = a.step(action), b.step(action)
        np.testing.assert_array_equal(oa["p"], ob["p"])
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(da, db)
        assert [i["failure"] for i in ia] == [i["failure"] for i in ib]
        assert [i["is_success"] for i in ia] == [i["is_success"] for i in ib]


def test_auto_reset_reports_the_terminal_observation(pair):
    a, _ = pair
    a.seed(0)
    a.reset()
    dones_seen = 0
    for _ in range(8):  # horizon 8: every sub-environment ends by now
        obs, _, dones, infos = a.step(np.zeros((4, 4)))
        for i in np.flatnonzero(dones):
            dones_seen += 1
            info = infos[i]
            assert set(info["terminal_observation"]) == {"p", "e", "proprio"}
            assert info["TimeLimit.truncated"] == (info["failure"] in ("no_grasp", "insufficient_lift"))
            np.testing.assert_array_equal(obs["e"][i], info["reset_info"]["e"])  # obs is the new episode's
    assert dones_seen >= 4
    assert a.get_attr("config")[0].horizon == 8 and len(a.env_method("render")) == 4


def test_bad_layout_is_rejected_before_any_process_starts():
    with pytest.raises(ValueError, match="envs_per_worker"):
        BatchedSubprocVecEnv(2, 0)
    with pytest.raises(ValueError, match="horizon"):
        BatchedSubprocVecEnv(1, 1, horizon=0)


def test_sb3_sac_learns_through_it():
    from stable_baselines3 import SAC

    envs = BatchedSubprocVecEnv(1, 2, snapshot=False, horizon=10)
    model = SAC("MultiInputPolicy", envs, learning_starts=20, batch_size=16, buffer_size=500, seed=0)
    model.learn(total_timesteps=60)
    assert model.num_timesteps >= 60
    envs.close()
