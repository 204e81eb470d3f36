"""`grammar fit` end to end on a tiny configuration: artifacts, metrics, figures, resume, no silent overwrite."""

import json
import shutil
from collections import Counter

import numpy as np
import pytest

from adaptgrasp.grammar.dataset import DatasetConfig, load_split
from adaptgrasp.grammar.encoder import GrammarEncoder
from adaptgrasp.grammar.train import FitConfig, exposed_faces, fit
from adaptgrasp.grammar.voxels import VoxelGrid
from adaptgrasp.sim.task import GraspLiftEnv

TINY = FitConfig(
    data=DatasetConfig(episodes=24, held_out_episodes=8, shard_size=12, grid=VoxelGrid(resolution=16)),
    target_latents=(8, 16), target_steps=80, gripper_steps=6, fusion_steps=150, batch_size=8, width=4,
    checkpoint_every=40, n_train_grippers=10,
)
"""Small, and still long enough to learn: a fit that learned nothing fails the baselines below (at 12 steps per
model it measured held-out IoU 0.07-0.17 against the mean shape's 0.43, and e RMSE at the level of predicting 0)."""


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    out = tmp_path_factory.mktemp("fit")
    return out, fit(out, TINY, progress=False)


def test_fit_writes_artifacts_metrics_and_figures(fitted):
    out, metrics = fitted
    assert set(metrics["targets"]) == {f"target_{m}_{d}" for m in ("perceived", "privileged") for d in (8, 16)}
    # every target autoencoder beats one shape for all held-out targets (the voxels at least half the training
    # targets occupy), on the same data
    held = load_split(out / "data", "held_out_objects")
    counts = Counter(str(i).split("/")[0] for i in held["object_id"])
    for name, t in metrics["targets"].items():
        assert t["held_out_iou"] > t["mean_shape_iou"] > 0.2, name
        # each held-out family's mean IoU: the overall one is their average weighted by the family's samples
        by_family = t["held_out_iou_by_family"]
        assert set(by_family) == set(counts) and len(counts) >= 3
        weighted = sum(by_family[f] * n for f, n in counts.items()) / sum(counts.values())
        assert weighted == pytest.approx(t["held_out_iou"], abs=1e-3)
    assert set(metrics["fusion"]) == {"latent_env", "latent"}
    for variant, m in metrics["fusion"].items():  # scored on the held-out objects and on the unseen-gripper split
        for scores in (m, m["held_out_grippers"]):
            assert scores["e_rmse_of_zero"] == pytest.approx(0.58, abs=0.08)  # e roughly uniform in [-1, 1]
            if variant == "latent_env":  # e in its input: reconstructed well below predicting 0
                assert scores["e_rmse"] < 0.85 * scores["e_rmse_of_zero"], scores
            else:  # no e in its input: it cannot do much better than predicting 0
                assert scores["e_rmse"] > 0.9 * scores["e_rmse_of_zero"], scores
        assert m["held_out_grippers"] != {k: m[k] for k in ("e_rmse", "e_rmse_of_zero", "q_error_deg")}
    assert json.loads((out / "metrics.json").read_text())["artifacts"] == metrics["artifacts"]
    for name in ("losses.png", "target_encoding.png"):
        assert (out / "figures" / name).stat().st_size > 1000
    assert any((out / "tensorboard").iterdir())
    env = GraspLiftEnv(start_yaw=1.0)
    _, info = env.reset(seed=3)
    for variant in ("latent_env", "latent"):
        encoder = GrammarEncoder.load(out / metrics["artifacts"][variant])
        assert encoder.content_hash == metrics["fusion"][variant]["artifact_hash"]
        codes = encoder.encode_env(env, info)
        assert codes["z_0"].shape == (32,) and np.array_equal(codes["z_C"][-8:], info["e"])
    assert not GrammarEncoder.load(out / metrics["artifacts"]["latent"]).fusion.config.inject_env
    env.close()


def test_rerun_resumes_without_retraining(fitted):
    out, metrics = fitted
    again = fit(out, TINY, progress=False)
    assert again["targets"] == metrics["targets"] and again["fusion"] == metrics["fusion"]
    assert again["wall_s_this_run"] < metrics["wall_s_this_run"]


def test_an_interrupted_stage_resumes_from_its_checkpoint(fitted, tmp_path):
    out, first = fitted
    shutil.copytree(out, tmp_path / "a")  # a copy: the other tests keep the finished fit
    (tmp_path / "a" / "checkpoints" / "target_perceived_16.done.pt").unlink()  # as if stopped mid-stage
    (tmp_path / "a" / "metrics.json").unlink()
    resumed = fit(tmp_path / "a", TINY, progress=False)
    without_time = lambda m: {k: v for k, v in m.items() if k != "wall_s"}  # noqa: E731
    key = "target_perceived_16"
    assert without_time(resumed["targets"][key]) == without_time(first["targets"][key])
    assert resumed["targets"][key]["wall_s"] > 0


def test_a_different_configuration_is_refused(fitted):
    out, _ = fitted
    with pytest.raises(ValueError, match="different configuration"):
        fit(out, FitConfig(data=TINY.data, target_steps=13), progress=False)
    with pytest.raises(ValueError, match="fit.target_steps"):
        FitConfig(target_steps=0)
    with pytest.raises(ValueError, match="perceived"):
        FitConfig(input_modes=("privileged",))


def test_bench_grammar_reports_the_issue_figures(fitted, capsys):
    from adaptgrasp.cli import main

    out, metrics = fitted
    assert main(["bench", "grammar", "--fit", str(out), "--encode-episodes", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["held_out_iou"]) == {f"{m}_{d}" for m in ("perceived", "privileged") for d in (8, 16)}
    assert result["e_rmse"]["latent_env"] == metrics["fusion"]["latent_env"]["e_rmse"]
    assert result["held_out_grippers"]["latent"] == metrics["fusion"]["latent"]["held_out_grippers"]
    assert result["encode_ms_median"] > 0 and result["command"].startswith("adaptgrasp bench grammar")


def test_exposed_faces_are_the_surface_of_the_occupied_voxels():
    grid = np.zeros((3, 3, 3), bool)
    grid[1, 1, 1] = True
    corners, normals = exposed_faces(grid)
    assert corners.shape == (6, 4, 3)
    assert sorted(map(tuple, normals)) == sorted(map(tuple, np.vstack([np.eye(3), -np.eye(3)])))
    np.testing.assert_allclose(corners.mean(axis=1) - 1.5, 0.5 * normals)  # each on the side its normal points to
    grid[1, 1, 2] = True  # a neighbour hides the shared face on both voxels
    assert len(exposed_faces(grid)[0]) == 10
    block = np.ones((2, 3, 4), bool)
    corners, normals = exposed_faces(block)
    assert len(corners) == 2 * (2 * 3 + 3 * 4 + 2 * 4)  # only the block's outer surface
    centres = corners.mean(axis=1)
    assert np.all(np.isclose(centres, 0) | np.isclose(centres, block.shape), where=normals != 0)
    assert exposed_faces(np.zeros((4, 4, 4)))[0].shape == (0, 4, 3)
    with pytest.raises(ValueError, match="3-D"):
        exposed_faces(np.ones((4, 4)))
