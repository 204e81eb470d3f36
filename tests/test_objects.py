"""Tests of the grasp-target generator and loaders (adaptgrasp.sim.objects)."""

from __future__ import annotations

import json
import warnings

import mujoco
import numpy as np
import pytest
import trimesh

from adaptgrasp.sim import objects
from adaptgrasp.sim.objects import (
    FAMILIES,
    FAMILY_LIMITS,
    EVERYDAY_FAMILIES,
    FLAT_THIN_FAMILIES,
    SMALL_IRREGULAR_FAMILIES,
    HELD_OUT_FAMILIES,
    TRAIN_FAMILIES,
    SizeLimits,
    Target,
    generate_target_set,
    load_mesh_folder,
    scan_mesh_folder,
    load_target_set,
    make_target,
    sample_target_ids,
    target_from_id,
    target_from_mesh_file,
)

LIMITS = SizeLimits()
TOL = 1e-12  # metres


def assert_same_target(a: Target, b: Target) -> None:
    assert a.id == b.id and a.family == b.family and a.seed == b.seed and a.source == b.source
    assert a.params == b.params
    assert a.vertices.dtype == b.vertices.dtype == np.float64
    assert a.faces.dtype == b.faces.dtype == np.int32
    assert a.vertices.tobytes() == b.vertices.tobytes()
    assert a.faces.tobytes() == b.faces.tobytes()
    assert (a.density, a.volume, a.nominal_mass, a.extents, a.rest_height) == (
        b.density,
        b.volume,
        b.nominal_mass,
        b.extents,
        b.rest_height,
    )


def support_contains_centroid(target: Target) -> bool:
    """Whether the mesh's lowest facet is horizontal and has the centre of mass above it."""
    v, f = target.vertices, target.faces
    bottom = np.isclose(v[f][:, :, 2], -target.rest_height, rtol=0, atol=1e-12).all(axis=1)
    if not bottom.any():
        return False
    normals = np.cross(v[f][:, 1] - v[f][:, 0], v[f][:, 2] - v[f][:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    assert (normals[bottom][:, 2] < -1 + 1e-9).all()  # the lowest facet is flat and faces down
    tri = v[f][bottom][:, :, :2]
    edges = np.roll(tri, -1, axis=1) - tri
    # Inside a downward (clockwise seen from above) triangle: the origin is right of every edge.
    sides = edges[:, :, 0] * (0 - tri[:, :, 1]) - edges[:, :, 1] * (0 - tri[:, :, 0])
    # Tolerance: symmetric shapes put the centroid exactly on a diagonal between two triangles.
    return bool((sides <= 1e-12 * target.rest_height**2).all(axis=1).any())


def assert_valid_mesh(target: Target) -> None:
    v, f = target.vertices, target.faces
    assert v.ndim == 2 and v.shape[1] == 3 and f.ndim == 2 and f.shape[1] == 3
    assert not v.flags.writeable and not f.flags.writeable
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0  # outward faces: positive signed volume
    assert mesh.area_faces.min() > 1e-12  # no degenerate slivers
    assert mesh.volume == pytest.approx(target.volume, rel=1e-9)
    assert mesh.convex_hull.volume == pytest.approx(mesh.volume, rel=1e-6)  # convex
    scale = np.ptp(v, axis=0).max()
    assert np.abs(mesh.center_mass).max() < 1e-9 * scale
    assert target.nominal_mass == pytest.approx(target.density * target.volume, rel=1e-12)
    assert target.extents == pytest.approx(tuple(np.ptp(v, axis=0)), abs=TOL)
    assert target.rest_height == -v[:, 2].min() > 0
    assert support_contains_centroid(target)
    json.dumps(target.manifest_entry())


def assert_within(target: Target, limits: SizeLimits) -> None:
    length, width, height = target.extents
    assert width <= length + TOL  # convention: x is the longest, y the narrowest horizontal extent
    assert limits.min_width - TOL <= width <= limits.max_width + TOL
    assert length <= limits.max_length + TOL
    assert limits.min_height - TOL <= height <= limits.max_height + TOL


def test_family_split() -> None:
    assert not set(HELD_OUT_FAMILIES) & set(TRAIN_FAMILIES)
    extra = FLAT_THIN_FAMILIES + SMALL_IRREGULAR_FAMILIES
    assert not set(extra) & set(TRAIN_FAMILIES + HELD_OUT_FAMILIES)
    assert set(HELD_OUT_FAMILIES) | set(TRAIN_FAMILIES) | set(extra) == set(FAMILIES)
    assert EVERYDAY_FAMILIES == TRAIN_FAMILIES[:6] + extra  # every family but the held-out ones, in FAMILIES order
    assert len(set(FAMILIES)) == len(FAMILIES) == 13
    assert HELD_OUT_FAMILIES == ("hex_prism", "superquadric")
    assert TRAIN_FAMILIES == ("box", "cylinder", "ellipsoid", "capsule", "tri_prism", "morphed_cube")


@pytest.mark.parametrize("family", FAMILIES)
def test_deterministic_per_seed(family: str) -> None:
    assert_same_target(make_target(family, 7), make_target(family, 7))
    a, b = make_target(family, 7), make_target(family, 8)
    assert a.params != b.params and a.nominal_mass != b.nominal_mass
    assert a.vertices.shape != b.vertices.shape or not np.array_equal(a.vertices, b.vertices)


@pytest.mark.parametrize("family", FAMILIES)
def test_family_shapes_are_valid(family: str) -> None:
    masses = []
    for seed in range(50):
        target = make_target(family, seed)
        assert target.id == f"{family}/{seed}" and target.family == family and target.seed == seed
        assert target.source is None
        assert_valid_mesh(target)
        assert_within(target, FAMILY_LIMITS.get(family, LIMITS))
        assert len(target.faces) <= 400
        assert LIMITS.mass_range[0] <= target.nominal_mass <= LIMITS.mass_range[1]
        assert all(type(value) is float for value in target.params.values())
        masses.append(target.nominal_mass)
    assert np.ptp(masses) > 0.05  # mass really is drawn per target


@pytest.mark.parametrize("family", FAMILIES)
def test_custom_limits_are_respected(family: str) -> None:
    limits = SizeLimits(
        min_width=0.03, max_width=0.035, max_length=0.05, min_height=0.031, max_height=0.034,
        mass_range=(0.1, 0.11),
    )
    for seed in range(10):
        target = make_target(family, seed, limits)
        assert_within(target, limits)
        assert 0.1 <= target.nominal_mass <= 0.11


def test_round_shapes_keep_their_shortest_axis_vertical() -> None:
    for family in ("ellipsoid", "superquadric", "capsule"):
        for seed in range(20):
            length, width, height = make_target(family, seed).extents
            assert height <= width + TOL <= length + 2 * TOL


def test_size_limits_validate() -> None:
    with pytest.raises(ValueError, match="max_width"):
        SizeLimits(min_width=0.06)
    with pytest.raises(ValueError, match="min_height"):
        SizeLimits(min_height=0.09)
    with pytest.raises(ValueError, match="mass_range"):
        SizeLimits(mass_range=(0.0, 10.0))
    with pytest.raises(ValueError, match="ellipsoid"):
        make_target("ellipsoid", 0, SizeLimits(max_width=0.028))  # no width >= min_height possible


@pytest.mark.parametrize("family", FAMILIES)
def test_mujoco_loads_mesh_with_nominal_mass(family: str) -> None:
    target = make_target(family, 3)
    spec = mujoco.MjSpec()
    spec.add_mesh(name="target", uservert=target.vertices.ravel().tolist(), userface=target.faces.ravel().tolist())
    body = spec.worldbody.add_body(name="target")
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="target", density=target.density)
    model = spec.compile()
    assert model.body_mass[1] == pytest.approx(target.nominal_mass, rel=0.01)
    # MuJoCo re-centres meshes at their centroid: ours already is, so the shift is ~0.
    assert np.abs(model.geom_pos[0]).max() < 1e-6


def test_target_from_id() -> None:
    assert_same_target(target_from_id("box/3"), make_target("box", 3))
    assert_same_target(target_from_id("superquadric/12"), make_target("superquadric", 12))
    bad_ids = [
        ("nope/1", "unknown family"), ("box/x", "bad seed"), ("box", "malformed"), ("box/-1", "bad seed"),
        ("/3", "malformed")
    ]
    for bad, reason in bad_ids:
        with pytest.raises(ValueError, match=reason) as info:
            target_from_id(bad)
        assert all(family in str(info.value) for family in FAMILIES)
    with pytest.raises(ValueError, match="target_from_mesh_file"):
        target_from_id("mesh/mug")


def test_make_target_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="hex_prism"):
        make_target("sphere", 0)
    for seed in (-1, 1.5, True):
        with pytest.raises(ValueError, match="seed"):
            make_target("box", seed)


def test_sample_target_ids() -> None:
    ids = sample_target_ids(np.random.default_rng(0), 200, seeds=range(5, 10))
    assert ids == sample_target_ids(np.random.default_rng(0), 200, seeds=range(5, 10))
    families = {i.split("/")[0] for i in ids}
    assert families == set(TRAIN_FAMILIES)
    assert {int(i.split("/")[1]) for i in ids} <= set(range(5, 10))
    assert target_from_id(ids[0]).id == ids[0]
    with pytest.raises(ValueError, match="accepted families"):
        sample_target_ids(np.random.default_rng(0), 3, families=("box", "cone"))


# --- user meshes -------------------------------------------------------------------------------


def write_meshes(folder) -> None:
    folder.mkdir(exist_ok=True)
    trimesh.creation.box((0.4, 0.3, 0.35)).export(folder / "big_box.OBJ")  # upper-case suffix
    trimesh.creation.icosphere(subdivisions=2, radius=0.02).export(folder / "ball.stl")
    (folder / "notes.txt").write_text("not a mesh")


def test_load_mesh_folder_scales_into_limits(tmp_path) -> None:
    write_meshes(tmp_path)
    targets = load_mesh_folder(tmp_path)
    assert [t.id for t in targets] == ["mesh/ball", "mesh/big_box"]  # sorted by file name
    for target in targets:
        assert target.family == "mesh" and target.seed == -1
        assert target.source is not None and target.source.endswith(target.id.split("/")[1] + target.source[-4:])
        assert_valid_mesh(target)
        assert_within(target, LIMITS)
        assert LIMITS.mass_range[0] <= target.nominal_mass <= LIMITS.mass_range[1]
        json.dumps(target.manifest_entry())
    ball, box = targets
    assert ball.params["scale"] == 1.0  # already fits: kept at its file's size
    assert box.extents == pytest.approx((0.4 / 6, 0.3 / 6, 0.35 / 6))  # width 0.3 -> max_width 0.05
    for again, target in zip(load_mesh_folder(tmp_path), targets):
        assert_same_target(again, target)
    assert ball.nominal_mass != box.nominal_mass  # the file stem feeds the mass seed


def test_user_mesh_is_laid_on_a_stable_face_and_aligned(tmp_path) -> None:
    # A box standing on an edge (rotated 45 deg about x) and turned 30 deg about z.
    mesh = trimesh.creation.box((0.07, 0.04, 0.03))
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 4, [1, 0, 0]))
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 6, [0, 0, 1]))
    mesh.apply_translation([1.0, 2.0, 3.0])
    mesh.export(tmp_path / "tilted.stl")
    target = target_from_mesh_file(tmp_path / "tilted.stl")
    assert_valid_mesh(target)  # includes: rests on a horizontal face with the centroid above it
    assert target.params["scale"] == 1.0
    # The nearest face plane is one of the two largest faces: it lies flat, long side along x.
    assert target.extents == pytest.approx((0.07, 0.04, 0.03), abs=1e-6)  # STL stores float32
    rotation = np.array(target.params["rotation"])
    file_vertices = np.asarray(trimesh.load(tmp_path / "tilted.stl").vertices)
    mapped = (file_vertices - target.params["file_centroid"]) @ rotation.T * target.params["scale"]
    assert np.abs(np.sort(mapped, axis=0) - np.sort(target.vertices, axis=0)).max() < 1e-12


def test_user_mesh_keeps_upright_file_orientation(tmp_path) -> None:
    trimesh.creation.cylinder(radius=0.015, height=0.07, sections=24).export(tmp_path / "bottle.obj")
    target = target_from_mesh_file(tmp_path / "bottle.obj")
    assert target.extents[2] == pytest.approx(0.07)  # standing, as in the file, not laid down


def test_user_mesh_warnings(tmp_path) -> None:
    trimesh.creation.box((0.2, 0.2, 0.002)).export(tmp_path / "plate.stl")
    with pytest.warns(UserWarning, match="no uniform scale") as record:
        target = target_from_mesh_file(tmp_path / "plate.stl")
    assert "plate.stl" in str(record[0].message)
    assert target.extents[1] == pytest.approx(LIMITS.max_width)  # the upper bounds still hold

    annulus = trimesh.creation.annulus(r_min=0.01, r_max=0.02, height=0.04)
    annulus.export(tmp_path / "ring.obj")
    with pytest.warns(UserWarning, match="not convex"):
        assert_valid_mesh(target_from_mesh_file(tmp_path / "ring.obj"))

    open_box = trimesh.creation.box((0.03, 0.04, 0.05))
    open_box.update_faces(np.arange(10))
    open_box.export(tmp_path / "open.obj")
    with pytest.warns(UserWarning, match="not watertight"):
        assert_valid_mesh(target_from_mesh_file(tmp_path / "open.obj"))

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        trimesh.creation.box((0.04, 0.03, 0.05)).export(tmp_path / "fine.obj")
        target_from_mesh_file(tmp_path / "fine.obj")  # a fitting, convex, closed mesh: no warning


@pytest.mark.parametrize(
    ("name", "content", "reason"),
    [
        ("garbage.obj", "hello, this is not a mesh\n", "no triangles"),
        ("empty.stl", "", "no triangles"),
        ("nan.obj", "v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n", "NaN"),
        ("flat.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n", "degenerate"),
        ("mesh.ply", "ply\n", "unsupported format"),
    ],
)
def test_broken_mesh_files_raise(tmp_path, name: str, content: str, reason: str) -> None:
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(ValueError, match=reason) as info:
        target_from_mesh_file(path)
    assert name in str(info.value)


def test_a_mesh_folder_is_a_dataset_its_broken_files_are_skipped_and_reported(tmp_path) -> None:
    trimesh.creation.box((0.04, 0.03, 0.05)).export(tmp_path / "crate.obj")
    trimesh.creation.cylinder(radius=0.02, height=0.06).export(tmp_path / "can.stl")
    (tmp_path / "nan.obj").write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n")
    (tmp_path / "empty.stl").write_text("")
    (tmp_path / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n")
    (tmp_path / "garbage.obj").write_text("hello\n")
    trimesh.creation.box((0.04, 0.03, 0.05)).export(tmp_path / "crate.STL")  # the id mesh/crate again
    (tmp_path / "notes.txt").write_text("not a mesh: not looked at")
    targets, skipped = scan_mesh_folder(tmp_path)
    assert [t.id for t in targets] == ["mesh/can", "mesh/crate"]
    reasons = {s["file"]: s["reason"] for s in skipped}
    # files are read in name order: crate.STL gives mesh/crate first, so crate.obj is the duplicate
    assert set(reasons) == {"nan.obj", "empty.stl", "flat.obj", "garbage.obj", "crate.obj"}
    assert "NaN" in reasons["nan.obj"] and "no triangles" in reasons["empty.stl"]
    assert "degenerate" in reasons["flat.obj"] and "crate.STL and crate.obj both give target id mesh/crate" in \
        reasons["crate.obj"]
    with pytest.raises(ValueError, match="crate.STL and crate.obj"):  # strict: refused at the first unusable file
        scan_mesh_folder(tmp_path, strict=True)
    for good in ("crate.STL", "crate.obj", "can.stl"):
        (tmp_path / good).unlink()
    with pytest.raises(ValueError, match=r"holds no usable mesh \(4 skipped: "):
        scan_mesh_folder(tmp_path)


def test_broken_mesh_folders_raise(tmp_path) -> None:
    with pytest.raises(ValueError, match="no such file"):
        target_from_mesh_file(tmp_path / "missing.obj")
    with pytest.raises(ValueError, match="holds no .obj or .stl") as info:
        load_mesh_folder(tmp_path)
    assert str(tmp_path) in str(info.value)
    with pytest.raises(ValueError, match="does not exist") as info:
        load_mesh_folder(tmp_path / "nowhere")
    assert "nowhere" in str(info.value)
    (tmp_path / "bad.obj").write_text("garbage\n")
    with pytest.raises(ValueError, match="bad.obj"):
        load_mesh_folder(tmp_path)
    (tmp_path / "bad.obj").unlink()
    trimesh.creation.box((0.04, 0.03, 0.05)).export(tmp_path / "dup.obj")
    trimesh.creation.box((0.04, 0.03, 0.05)).export(tmp_path / "dup.STL")
    with pytest.raises(ValueError, match="mesh/dup"):
        load_mesh_folder(tmp_path)


# --- target sets on disk -----------------------------------------------------------------------


def test_generate_and_load_target_set(tmp_path) -> None:
    out = tmp_path / "set"
    manifest = generate_target_set(out, 20, progress=False)
    entries = manifest["targets"]
    assert len(entries) == 20
    expected = [make_target(TRAIN_FAMILIES[i % 6], i // 6) for i in range(20)]
    assert [e["id"] for e in entries] == [t.id for t in expected]
    assert entries == [t.manifest_entry() for t in expected]
    assert manifest["limits"] == {**vars(LIMITS), "mass_range": list(LIMITS.mass_range)}
    assert manifest["format_version"] == objects.FORMAT_VERSION
    assert json.loads((out / "manifest.json").read_text()) == manifest
    for loaded, target in zip(load_target_set(out), expected, strict=True):
        assert_same_target(loaded, target)

    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*")}
    assert generate_target_set(out, 20, progress=False) == manifest  # no-op
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == stamps

    with pytest.raises(ValueError, match="different target set"):
        generate_target_set(out, 21, progress=False)
    with pytest.raises(ValueError, match="different target set"):
        generate_target_set(out, 20, families=HELD_OUT_FAMILIES, progress=False)


def test_generate_without_meshes_and_other_families(tmp_path) -> None:
    manifest = generate_target_set(
        tmp_path, 5, families=HELD_OUT_FAMILIES, first_seed=100, progress=False, write_meshes=False
    )
    ids = ["hex_prism/100", "superquadric/100", "hex_prism/101", "superquadric/101", "hex_prism/102"]
    assert [e["id"] for e in manifest["targets"]] == ids
    assert sorted(p.name for p in tmp_path.iterdir()) == ["header.json", "manifest.json"]
    for loaded, entry in zip(load_target_set(tmp_path), manifest["targets"], strict=True):
        assert_same_target(loaded, target_from_id(entry["id"]))


def test_generate_resumes_from_finished_shards(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(objects.sets, "_SHARD_SIZE", 4)
    manifest = generate_target_set(tmp_path, 10, progress=False)
    shards = sorted((tmp_path / "meshes").iterdir())
    assert [p.name for p in shards] == ["shard_00000.npz", "shard_00001.npz", "shard_00002.npz"]
    (tmp_path / "manifest.json").unlink()  # as if interrupted before the manifest was written
    shards[1].unlink()
    kept = shards[0].stat().st_mtime_ns
    assert generate_target_set(tmp_path, 10, progress=False) == manifest
    assert shards[0].stat().st_mtime_ns == kept and shards[1].exists()
    assert [t.id for t in load_target_set(tmp_path)] == [e["id"] for e in manifest["targets"]]
    (tmp_path / "manifest.json").unlink()
    with pytest.raises(ValueError, match="different target set"):
        generate_target_set(tmp_path, 12, progress=False)  # the shards on disk are another set's


def test_generate_refuses_foreign_folder(tmp_path) -> None:
    (tmp_path / "results.csv").write_text("precious")
    with pytest.raises(ValueError, match="refusing") as info:
        generate_target_set(tmp_path, 3, progress=False)
    assert "results.csv" in str(info.value)
    with pytest.raises(ValueError, match="no manifest.json"):
        load_target_set(tmp_path)
    with pytest.raises(ValueError, match="positive integer"):
        generate_target_set(tmp_path / "new", 0, progress=False)
    with pytest.raises(ValueError, match="accepted families"):
        generate_target_set(tmp_path / "new", 3, families=("box", "cone"), progress=False)


def test_flat_and_thin_families_are_flatter_and_thinner_than_the_default_limits_and_graspable() -> None:
    from adaptgrasp.sim.episodes import run_episodes
    from adaptgrasp.sim.scripted import Oracle, ScriptedController
    from adaptgrasp.sim.task import GraspLiftEnv

    heights = [make_target(f, s).extents[2] for f in ("disc", "slab") for s in range(30)]
    assert max(heights) <= 0.02 + TOL and min(heights) < LIMITS.min_height / 2
    assert max(make_target("rod", s).extents[1] for s in range(30)) < LIMITS.min_width
    for family in FLAT_THIN_FAMILIES:  # the e-aware oracle lifts them (300 randomized episodes: 0.97-1.00)
        env = GraspLiftEnv(snapshot=False, object_families=(family,))
        records = run_episodes(env, Oracle(ScriptedController("adaptive")), range(8))
        assert sum(r["success"] for r in records) >= 7, family
        env.close()


def test_small_and_blob_families_are_small_and_lumpy_and_graspable() -> None:
    from adaptgrasp.sim.episodes import run_episodes
    from adaptgrasp.sim.scripted import Oracle, ScriptedController
    from adaptgrasp.sim.task import GraspLiftEnv

    small = [make_target("small", s) for s in range(30)]
    assert max(max(t.extents) for t in small) <= 0.03 + TOL  # everything under 3 cm, below the default 3 cm height
    kinds = {"radius": "cylinder", "semi_axis_x": "ellipsoid", "length": "box"}
    assert {next(kinds[k] for k in kinds if k in t.params) for t in small} == {"box", "cylinder", "ellipsoid"}
    blobs = [make_target("blob", s) for s in range(30)]
    for t in blobs:  # a hull of 2-4 lobes: many vertices, and a flat bottom face to rest on
        assert len(t.vertices) > 20
        bottom = t.vertices[np.isclose(t.vertices[:, 2], t.vertices[:, 2].min(), atol=1e-6)]
        assert len(bottom) >= 3
    for family in SMALL_IRREGULAR_FAMILIES:  # the e-aware oracle lifts them (200 randomized episodes: 1.00, 0.96)
        env = GraspLiftEnv(snapshot=False, object_families=(family,))
        records = run_episodes(env, Oracle(ScriptedController("adaptive")), range(20))
        assert sum(r["success"] for r in records) >= 18, family
        env.close()
