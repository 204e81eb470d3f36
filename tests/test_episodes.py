"""The one episode runner (`sim.episodes`) and the one way to write files and resumable sets (`adaptgrasp.files`)."""

import json
import os

import numpy as np
import pytest

from adaptgrasp.files import close_set, open_set, write_atomic, write_json
from adaptgrasp.sim.episodes import run_episode, run_episodes, summarize
from adaptgrasp.sim.scripted import Oracle, ScriptedController
from adaptgrasp.sim.task import GraspLiftEnv


class _Scripted:
    """Records what the runner hands the policy."""

    def __init__(self):
        self.started, self.seen = [], []

    def start(self, env, obs, info):
        self.started.append((env, obs, info["object_id"]))

    def act(self, obs):
        self.seen.append(obs)
        return np.array([0.0, 0.0, -1.0, -1.0])


def test_an_episode_runs_from_its_seeded_reset_to_its_end_and_reports_what_was_drawn():
    env = GraspLiftEnv(snapshot=False, horizon=6)
    policy, steps = _Scripted(), []
    record, reset_info = run_episode(env, policy, 7, on_step=lambda *step: steps.append(step))
    again = env.reset(seed=7)
    assert policy.started[0][2] == reset_info["object_id"] == again[1]["object_id"]
    np.testing.assert_array_equal(policy.seen[0]["p"], again[0]["p"])  # the policy starts on the reset's observation
    assert record["length"] == len(steps) == len(policy.seen) == 6  # pushed into the table: the horizon ends it
    assert record["failure"] == "no_grasp" and not record["success"]
    assert record["return"] == pytest.approx(sum(s[3] for s in steps), abs=1e-3)
    assert (record["seed"], record["object_id"], record["physics"]) == (7, reset_info["object_id"],
                                                                         reset_info["physics"])
    for k, (obs, _, next_obs, *_) in enumerate(steps):  # the observation acted on, then the one that followed
        np.testing.assert_array_equal(obs["p"], policy.seen[k]["p"])
        if k + 1 < len(steps):
            np.testing.assert_array_equal(next_obs["p"], policy.seen[k + 1]["p"])
    env.close()


def test_the_oracle_through_the_runner_is_the_oracle_stepped_by_hand():
    env = GraspLiftEnv(snapshot=False, randomize_physics=False)
    records = run_episodes(env, Oracle(ScriptedController("fixed")), range(3))
    controller = ScriptedController("fixed")
    for record in records:
        env.reset(seed=record["seed"])
        controller.reset(env)
        total, length, done = 0.0, 0, False
        while not done:
            _, reward, terminated, truncated, info = env.step(controller.act(env))
            total, length, done = total + reward, length + 1, terminated or truncated
        assert (record["success"], record["length"]) == (info["success"], length)
        assert record["return"] == pytest.approx(total, abs=1e-4)
    summary = summarize(records)
    assert summary["success_rate"] == sum(r["success"] for r in records) / 3 and summary["episodes"] == 3
    with pytest.raises(ValueError, match="at least one episode"):
        summarize([])
    env.close()


def test_an_atomic_write_replaces_the_file_whole_or_leaves_it(tmp_path):
    path = tmp_path / "result.json"
    write_json(path, {"a": 1})
    assert json.loads(path.read_text()) == {"a": 1}

    def broken(file):
        file.write("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_atomic(path, broken)
    assert json.loads(path.read_text()) == {"a": 1}  # the old file, untouched
    assert os.listdir(tmp_path) == ["result.json"]  # and no temporary left behind
    write_atomic(tmp_path / "blob.bin", b"\x00\x01")
    assert (tmp_path / "blob.bin").read_bytes() == b"\x00\x01"


def test_a_resumable_set_resumes_its_own_pieces_and_refuses_anything_else(tmp_path):
    header = {"n": 3}
    folder = tmp_path / "set"
    assert open_set(folder, header, "test set") is None  # nothing there yet: build it
    (folder / "piece_0").write_text("done")  # an interrupted build left a piece
    assert open_set(folder, header, "test set") is None and (folder / "piece_0").exists()
    with pytest.raises(ValueError, match="holds part of a different test set"):
        open_set(folder, {"n": 4}, "test set")
    manifest = close_set(folder, {**header, "pieces": ["piece_0"]})
    assert open_set(folder, header, "test set") == manifest  # complete: a rerun is a no-op
    (folder / "manifest.json").unlink()  # lost: the set's own pieces are found again
    assert open_set(folder, header, "test set") is None and (folder / "piece_0").exists()
    close_set(folder, manifest)
    with pytest.raises(ValueError, match="already holds a different test set"):
        open_set(folder, {"n": 4}, "test set")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("precious")
    with pytest.raises(ValueError, match=r"not empty and holds no test set \(notes.txt\)"):
        open_set(tmp_path / "other", header, "test set")
    assert (tmp_path / "other" / "notes.txt").read_text() == "precious"
