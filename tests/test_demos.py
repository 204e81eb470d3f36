"""Oracle episodes for seeding the replay buffer: what they hold and how they enter SB3's buffer."""

import numpy as np
import pytest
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


def _toy_transitions():
    """Episodes [0 1 2] (terminated), [3 4] (time limit), [5] (terminated); reward i, obs i, next_obs i + 1; the
    object held after steps 1, 2 and 4."""
    return [{"obs": np.full(2, i, np.float32), "next_obs": np.full(2, i + 1, np.float32),
             "action": np.full(1, 0.1 * i, np.float32), "reward": float(i),
             "terminated": i in (2, 5), "truncated": i == 4, "success": False, "is_grasped": i in (1, 2, 4)}
            for i in range(6)]


def test_add_to_buffer_puts_whole_episodes_in_columns():
    box = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    buffer = ReplayBuffer(100, box, spaces.Box(-1, 1, (1,), np.float32), device="cpu", n_envs=4)
    rows = add_to_buffer(buffer, _toy_transitions())
    assert rows == 3 and buffer.pos == 3
    # columns: episode 1, episode 2 (its last transition repeated), episode 3 (repeated), episode 1 again
    assert buffer.observations[:3, :, 0].T.tolist() == [[0, 1, 2], [3, 4, 4], [5, 5, 5], [0, 1, 2]]
    assert buffer.rewards[:3].T.tolist() == [[0, 1, 2], [3, 4, 4], [5, 5, 5], [0, 1, 2]]
    assert buffer.dones[:3].T.tolist() == [[0, 0, 1], [0, 1, 1], [1, 1, 1], [0, 0, 1]]
    # truncation is not termination
    assert buffer.timeouts[:3].T.tolist() == [[0, 0, 0], [0, 1, 1], [0, 0, 0], [0, 0, 0]]


def test_add_to_buffer_marks_the_states_that_hold_the_object():
    from adaptgrasp.learning.split_entropy import HeldReplayBuffer

    box = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    buffer = HeldReplayBuffer(100, box, spaces.Box(-1, 1, (1,), np.float32), device="cpu", n_envs=4)
    add_to_buffer(buffer, _toy_transitions())
    # next states: held after 1, 2, 4; states: the previous row's next state in the column, 0 after an episode end
    assert buffer.next_held[:3].T.tolist() == [[0, 1, 1], [0, 1, 1], [0, 0, 0], [0, 1, 1]]
    assert buffer.held[:3].T.tolist() == [[0, 0, 1], [0, 0, 0], [0, 0, 0], [0, 0, 1]]
    assert buffer.current_held.tolist() == [0, 0, 0, 0]  # every column ended with an episode


def test_add_to_buffer_refuses_an_unfinished_episode():
    box = spaces.Box(-np.inf, np.inf, (2,), np.float32)
    buffer = ReplayBuffer(100, box, spaces.Box(-1, 1, (1,), np.float32), device="cpu", n_envs=2)
    with pytest.raises(ValueError, match="finished episode"):
        add_to_buffer(buffer, _toy_transitions()[:4])
