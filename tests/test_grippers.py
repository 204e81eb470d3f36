import json

import numpy as np
import pytest

from adaptgrasp.sim.grippers import (
    HELD_OUT_FIRST_ID, PARAM_NAMES, GripperRanges, generate_gripper_set, held_out_ids, make_gripper, training_ids,
)


def test_deterministic_from_id_and_different_across_ids():
    a, b = make_gripper(7), make_gripper(7)
    assert a.params() == b.params()
    np.testing.assert_array_equal(a.voxels(16), b.voxels(16))
    assert make_gripper(8).params() != a.params()


def test_parameters_within_ranges_and_normalized_descriptor():
    ranges = GripperRanges()
    values = np.array([[make_gripper(i).params()[n] for n in PARAM_NAMES] for i in range(1000)])
    lows = np.array([getattr(ranges, n)[0] for n in PARAM_NAMES])
    highs = np.array([getattr(ranges, n)[1] for n in PARAM_NAMES])
    assert np.all(values >= lows) and np.all(values <= highs)
    normalized = np.stack([make_gripper(i).normalized() for i in range(1000)])
    np.testing.assert_allclose(normalized, 2 * (values - lows) / (highs - lows) - 1, rtol=1e-5, atol=1e-6)
    assert normalized.min() < -0.99 and normalized.max() > 0.99  # the 1,000 span their ranges


def test_voxels_match_open_geometry():
    g = make_gripper(3)
    grid = g.voxels(resolution=64, extent=0.18)
    voxel = 0.18 / 64
    filled_volume = grid.sum() * voxel**3
    box_volume = sum(8 * np.prod(half) for _, half in g.boxes_open())
    assert filled_volume == pytest.approx(box_volume, rel=0.15)
    # the gap between the open fingers is empty at the TCP
    assert not grid[32, 32, 32]
    descriptor = g.descriptor(resolution=16)
    assert descriptor["voxels"].shape == (16, 16, 16) and descriptor["params"].shape == (len(PARAM_NAMES),)


def test_held_out_ids_are_disjoint_from_training():
    train, held = set(training_ids(1000)), set(held_out_ids(100))
    assert not train & held
    assert all(make_gripper(i).held_out for i in held) and not any(make_gripper(i).held_out for i in train)
    assert min(held) == HELD_OUT_FIRST_ID


def test_every_gripper_fits_every_target_footprint():
    # The widest target footprint at any yaw is sqrt(max_width^2 + max_length^2) ~ 0.094 m.
    assert min(make_gripper(i).max_aperture for i in range(1000)) > 0.094


@pytest.mark.parametrize("bad", [-1, 1.5, "3", True])
def test_bad_ids_are_rejected(bad):
    with pytest.raises(ValueError, match="gripper id"):
        make_gripper(bad)


def test_bad_ranges_are_rejected():
    with pytest.raises(ValueError, match="grip_force"):
        GripperRanges(grip_force=(5.0, 1.0))


def test_generate_gripper_set_round_trip_and_no_overwrite(tmp_path):
    out = tmp_path / "grippers"
    manifest = generate_gripper_set(out, 20, resolution=8, progress=False)
    assert [g["id"] for g in manifest["grippers"]] == list(range(20))
    data = np.load(out / "descriptors.npz")
    voxels = np.unpackbits(data["voxels"], axis=-1)[..., :8].astype(bool)
    np.testing.assert_array_equal(voxels[5], make_gripper(5).voxels(8))
    np.testing.assert_allclose(data["params"][5], make_gripper(5).normalized())
    manifest = generate_gripper_set(out, 20, resolution=8, progress=False)
    assert manifest == json.loads((out / "manifest.json").read_text())
    with pytest.raises(ValueError, match="different gripper set"):
        generate_gripper_set(out, 21, resolution=8, progress=False)
    held = generate_gripper_set(tmp_path / "held", 3, held_out=True, resolution=8, progress=False)
    assert [g["id"] for g in held["grippers"]] == held_out_ids(3)
    with pytest.raises(ValueError, match="n must be"):
        generate_gripper_set(tmp_path / "x", 0, progress=False)
