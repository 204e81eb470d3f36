"""Oracle episodes for seeding the replay buffer: what they hold and how they enter SB3's buffer."""

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

from adaptgrasp.learning.demos import add_to_buffer, scripted_transitions
from adaptgrasp.learning.variants import make_variant_env
from adaptgrasp.sim.task import TaskConfig


def _episodes(transitions):
    ends = [i for i, t in enumerate(transitions) if t["terminated"] or t["truncated"]]
    return [transitions[a + 1:b + 1] for a, b in zip([-1] + ends[:-1], ends)]


def test_oracle_episodes_succeed_and_alternate_noise():
    env = make_variant_env("state", TaskConfig(randomize_physics=False))
    transitions = scripted_transitions(env, 4, seed=7)
    episodes = _episodes(transitions)
    assert len(episodes) == 4 and sum(len(e) for e in episodes) == len(transitions)
    clean = [e for i, e in enumerate(episodes) if i % 2 == 0]
    assert all(e[-1]["success"] and e[-1]["terminated"] for e in clean)  # the oracle lifts at nominal physics
    for e in episodes:  # consecutive transitions chain: next_obs of one is obs of the next
        assert all(np.array_equal(a["next_obs"], b["obs"]) for a, b in zip(e, e[1:]))
        assert all(env.action_space.contains(t["action"]) for t in e)
    again = scripted_transitions(env, 4, seed=7)
    assert all(np.array_equal(a["action"], b["action"]) for a, b in zip(transitions, again))
    env.close()


def test_add_to_buffer_keeps_rows_dones_and_timeouts():
    box = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = spaces.Box(-1, 1, (1,), np.float32)
    buffer = ReplayBuffer(100, box, action_space, device="cpu", n_envs=4)
    transitions = [{"obs": np.full(2, i, np.float32), "next_obs": np.full(2, i + 1, np.float32),
                    "action": np.full(1, 0.1 * (i % 10), np.float32), "reward": float(i),
                    "terminated": i == 2, "truncated": i == 4, "success": False} for i in range(6)]
    rows = add_to_buffer(buffer, transitions)
    assert rows == 2 and buffer.pos == 2
    stored = buffer.observations[:2].reshape(-1, 2)[:, 0]
    assert list(stored) == [0, 1, 2, 3, 4, 5, 4, 5]  # the partial last row repeats its own transitions
    assert list(buffer.rewards[:2].ravel()) == [0, 1, 2, 3, 4, 5, 4, 5]
    assert list(buffer.dones[:2].ravel()) == [0, 0, 1, 0, 1, 0, 1, 0]
    assert list(buffer.timeouts[:2].ravel()) == [0, 0, 0, 0, 1, 0, 1, 0]  # truncation is not termination
