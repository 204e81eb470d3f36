"""Third-party mesh sets: fetched into a folder from a pinned, checksummed archive, refused when it does not match,
and resolved by name by `eval --objects`."""

import dataclasses
import hashlib
import io
import json
import tarfile

import pytest
import trimesh

from adaptgrasp.sim.objects import scan_mesh_folder, third_party

PREFIX = "pkg-1.0/pkg/meshes/"


def _archive(path, names):
    with tarfile.open(path, "w:gz") as tar:
        for name in names:
            data = trimesh.creation.box((0.04, 0.03, 0.05)).export(file_type="stl")
            info = tarfile.TarInfo(PREFIX + name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
        readme = b"not a mesh"
        info = tarfile.TarInfo("pkg-1.0/README.md")
        info.size = len(readme)
        tar.addfile(info, io.BytesIO(readme))
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def fake_set(tmp_path, monkeypatch):
    archive = tmp_path / "pkg-1.0.tar.gz"
    digest = _archive(archive, ["a.stl", "b.stl"])
    spec = dataclasses.replace(third_party.SETS["ycb"], name="fake", archive=archive.name, sha256=digest,
                               members=PREFIX, meshes=2)
    monkeypatch.setitem(third_party.SETS, "fake", spec)
    return archive


def test_a_fetched_set_is_a_mesh_folder_with_its_source_and_licence(tmp_path, fake_set):
    root = tmp_path / "objects"
    with pytest.raises(ValueError, match="adaptgrasp data third-party fake"):
        third_party.folder_of("fake", root)
    folder = third_party.fetch("fake", root, archive=fake_set)
    assert folder == root / "fake" == third_party.folder_of("fake", root)
    source = json.loads((folder / third_party.SOURCE_FILE).read_text())
    assert source["files"] == ["a.stl", "b.stl"] and source["licence"].startswith("CC BY")
    targets, skipped = scan_mesh_folder(folder)
    assert len(targets) == 2 and not skipped
    # safe to repeat: a complete set is left as it is (no archive needed)
    (folder / "a.stl").touch()
    assert third_party.fetch("fake", root, archive=tmp_path / "missing.tar.gz") == folder


def test_an_archive_that_does_not_match_its_checksum_leaves_nothing(tmp_path, fake_set):
    other = tmp_path / "other.tar.gz"
    _archive(other, ["a.stl", "b.stl", "c.stl"])
    root = tmp_path / "objects"
    with pytest.raises(ValueError, match="SHA-256 does not match"):
        third_party.fetch("fake", root, archive=other)
    assert not (root / "fake").exists() and list(root.iterdir()) == []
    with pytest.raises(ValueError, match="unknown third-party set 'nope'"):
        third_party.fetch("nope", root)


def test_eval_resolves_a_set_by_name(tmp_path, fake_set, monkeypatch):
    from adaptgrasp.evaluation.evaluate import EvalSpec
    from adaptgrasp.sim.config import TaskConfig

    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="adaptgrasp data third-party fake"):
        EvalSpec(objects="fake")
    third_party.fetch("fake", archive=fake_set)
    overrides = EvalSpec(objects="fake").task_overrides(TaskConfig())
    assert overrides["mesh_folder"] == str(third_party.DEFAULT_ROOT / "fake")
