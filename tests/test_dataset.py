"""Grammarization datasets: contents, held-out splits kept apart, resumable builds, no silent overwrite."""

import json

import numpy as np
import pytest

from adaptgrasp.grammar.dataset import DatasetConfig, build_split, content_hash, load_split
from adaptgrasp.grammar.voxels import VoxelGrid, iou
from adaptgrasp.sim.grippers import HELD_OUT_FIRST_ID
from adaptgrasp.sim.objects import HELD_OUT_FAMILIES

CONFIG = DatasetConfig(episodes=6, held_out_episodes=4, shard_size=4, grid=VoxelGrid(resolution=16))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("grammar_data")
    for split in ("train", "held_out_objects", "held_out_grippers"):
        build_split(out, split, CONFIG, progress=False)
    return out


def test_samples_hold_what_the_encoder_needs(built):
    data = load_split(built, "train")
    assert data["perceived"].shape == data["full"].shape == (6, 16, 16, 16)
    assert data["q"].shape == (6, 4) and data["e"].shape == (6, 8) and data["mass"].shape == (6,)
    np.testing.assert_allclose(np.linalg.norm(data["q"], axis=1), 1.0, atol=1e-6)
    assert len({tuple(q) for q in data["q"].round(4)}) == 6  # the start yaw is randomized: q carries information
    assert np.all(np.abs(data["e"]) <= 1.0)
    # the perceived grid overlaps the solid shape it must be completed into
    assert np.mean([iou(p, f) for p, f in zip(data["perceived"], data["full"])]) > 0.5


def test_held_out_objects_and_grippers_are_kept_apart(built):
    train = load_split(built, "train")
    objects = load_split(built, "held_out_objects")
    grippers = load_split(built, "held_out_grippers")
    train_ids = set(train["object_id"])
    assert not train_ids & set(objects["object_id"])
    assert all(int(i.split("/")[1]) >= 10_000 for i in objects["object_id"])
    assert all(g < HELD_OUT_FIRST_ID for g in train["gripper_id"])
    assert all(g >= HELD_OUT_FIRST_ID for g in grippers["gripper_id"])
    assert not any(i.split("/")[0] in HELD_OUT_FAMILIES for i in train["object_id"])


def test_interrupted_build_resumes_to_the_same_data(built, tmp_path):
    first = load_split(built, "train")
    whole, resumed = tmp_path / "whole", tmp_path / "resumed"
    build_split(whole, "train", CONFIG, progress=False)
    build_split(resumed, "train", CONFIG, progress=False)
    (resumed / "train" / "manifest.json").unlink()
    (resumed / "train" / "shard_00001.npz").unlink()  # as if stopped while writing the last shard
    build_split(resumed, "train", CONFIG, progress=False)
    again = load_split(resumed, "train")
    for key in first:
        np.testing.assert_array_equal(first[key], again[key])
    assert content_hash(resumed) == content_hash(whole)  # byte-identical shards and manifest


def test_a_different_dataset_is_never_written_over(built):
    manifest = json.loads((built / "train" / "manifest.json").read_text())
    assert build_split(built, "train", CONFIG, progress=False) == manifest  # same config: no work
    with pytest.raises(ValueError, match="different dataset"):
        build_split(built, "train", DatasetConfig(episodes=7, shard_size=4, grid=VoxelGrid(resolution=16)),
                    progress=False)


def test_bad_config_and_missing_split_are_reported(tmp_path):
    with pytest.raises(ValueError, match="dataset.fill"):
        DatasetConfig(fill="solid")
    with pytest.raises(ValueError, match="dataset.episodes"):
        DatasetConfig(episodes=0)
    with pytest.raises(ValueError, match="no complete dataset split"):
        load_split(tmp_path, "train")
    with pytest.raises(ValueError, match="split must be one of"):
        build_split(tmp_path, "validation", CONFIG, progress=False)
    assert not (tmp_path / "validation").exists()


def test_a_dataset_of_other_families_trains_on_them_and_holds_out_their_unseen_seeds():
    from adaptgrasp.grammar.dataset import split_env_kwargs
    from adaptgrasp.sim.objects import EVERYDAY_FAMILIES, FLAT_THIN_FAMILIES, HELD_OUT_FAMILIES, TRAIN_FAMILIES

    everyday = DatasetConfig(families=EVERYDAY_FAMILIES)
    assert split_env_kwargs("train", everyday)["object_families"] == EVERYDAY_FAMILIES
    held = split_env_kwargs("held_out_objects", everyday)["object_families"]
    assert set(held) == set(EVERYDAY_FAMILIES) | set(HELD_OUT_FAMILIES)
    default = split_env_kwargs("held_out_objects", DatasetConfig())["object_families"]
    assert set(default) == set(TRAIN_FAMILIES) | set(HELD_OUT_FAMILIES) and not set(default) & set(FLAT_THIN_FAMILIES)
    assert "families" not in DatasetConfig().to_dict() and everyday.to_dict()["families"] == EVERYDAY_FAMILIES
    with pytest.raises(ValueError, match="dataset.families"):
        DatasetConfig(families=("cube",))
