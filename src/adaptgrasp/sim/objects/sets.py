"""Target sets on disk: generated once, resumable, loaded back exactly."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from adaptgrasp.files import close_set, open_set, write_atomic
from adaptgrasp.sim.objects.families import (
    TRAIN_FAMILIES,
    _accepted,
    _check_family,
    make_target,
)
from adaptgrasp.sim.objects.target import SizeLimits, Target

FORMAT_VERSION = 1
"""Version of the on-disk target-set layout written by generate_target_set."""
_MANIFEST = "manifest.json"
_MESH_DIR = "meshes"
_SHARD_SIZE = 1000  # targets per npz shard: few files, and a resumed run redoes at most one shard

# ---------------------------------------------------------------------------------------------
# Target sets on disk:
#   out_dir/manifest.json              header (format, limits, families, ...) + one entry per target
#   out_dir/meshes/shard_00000.npz     up to _SHARD_SIZE targets: concatenated float64 vertices,
#                                      uint16 faces, offsets, the shard's entries and the set's key
# Built as a resumable set (adaptgrasp.files.open_set): manifest.json is written last, so its presence marks a
# complete set; shards already written by an interrupted run of the same set are reused.


def _limits_dict(limits: SizeLimits) -> dict:
    return {**asdict(limits), "mass_range": list(limits.mass_range)}


def _write_shard(path: Path, key: str, targets: list[Target]) -> None:
    vertex_counts = [len(t.vertices) for t in targets]
    if max(vertex_counts) > np.iinfo(np.uint16).max:
        raise ValueError(f"shard {path}: a target has too many vertices for uint16 faces")
    arrays = {
        "key": np.array(key),
        "entries": np.array(json.dumps([t.manifest_entry() for t in targets])),
        "vertices": np.concatenate([t.vertices for t in targets]),
        "faces": np.concatenate([t.faces for t in targets]).astype(np.uint16),
        "vertex_offsets": np.cumsum([0, *vertex_counts]),
        "face_offsets": np.cumsum([0, *(len(t.faces) for t in targets)]),
    }
    write_atomic(path, lambda file: np.savez_compressed(file, **arrays), "wb")


def _set_key(header: dict) -> str:
    """Fingerprint of a set's header, stored in each shard to tell its own shards from others'."""
    return hashlib.sha256(json.dumps(header, sort_keys=True).encode()).hexdigest()


def _read_shard(path: Path) -> dict:
    try:
        with np.load(path) as shard:
            return {name: shard[name] for name in shard.files}
    except Exception as exc:  # truncated or foreign file
        raise ValueError(f"cannot read target-set shard {path}: {exc}") from exc


def generate_target_set(
    out_dir: str | os.PathLike,
    n: int,
    families: Sequence[str] = TRAIN_FAMILIES,
    first_seed: int = 0,
    progress: bool = True,
    limits: SizeLimits = SizeLimits(),
    write_meshes: bool = True,
) -> dict:
    """Generate `n` targets round-robin over `families` into `out_dir` and return the manifest.

    Target i is make_target(families[i % len(families)], first_seed + i // len(families)).
    Calling again with the same arguments is a no-op, and an interrupted run resumes (finished
    shards are kept). Raises ValueError if `out_dir` holds a different target set or other files.
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if not families:
        raise ValueError(f"families must not be empty; accepted families: {_accepted()}")
    for family in families:
        _check_family(family)
    if isinstance(first_seed, bool) or not isinstance(first_seed, int) or first_seed < 0:
        raise ValueError(f"first_seed must be a non-negative integer, got {first_seed!r}")
    out = Path(out_dir)
    header = {
        "format": "adaptgrasp-target-set",
        "format_version": FORMAT_VERSION,
        "n": n,
        "families": list(families),
        "first_seed": first_seed,
        "limits": _limits_dict(limits),
        "shard_size": _SHARD_SIZE if write_meshes else None,
    }
    key = _set_key(header)
    mesh_dir = out / _MESH_DIR
    n_shards = -(-n // _SHARD_SIZE) if write_meshes else 0
    shard_paths = [mesh_dir / f"shard_{s:05d}.npz" for s in range(n_shards)]

    existing = open_set(out, header, "target set")
    if existing is not None:
        _read_manifest(out)  # its format, as load_target_set reads it
        missing = [p.name for p in shard_paths if not p.exists()]
        if missing:
            raise ValueError(f"{out}: its manifest lists shards that are gone ({', '.join(missing[:3])}); delete the "
                             "folder to build the set again")
        return existing
    if write_meshes:
        mesh_dir.mkdir(exist_ok=True)

    ids = [(families[i % len(families)], first_seed + i // len(families)) for i in range(n)]
    entries: list[dict] = []
    with tqdm(total=n, desc="targets", unit="target", disable=not progress) as bar:
        if not write_meshes:  # manifest only: load_target_set regenerates the meshes from the ids
            for family, seed in ids:
                entries.append(make_target(family, seed, limits).manifest_entry())
                bar.update()
        for s, shard_path in enumerate(shard_paths):
            chunk = ids[s * _SHARD_SIZE : (s + 1) * _SHARD_SIZE]
            if shard_path.exists():
                shard = _read_shard(shard_path)
                if str(shard.get("key")) != key:
                    raise ValueError(
                        f"{shard_path} belongs to a different target set; choose another folder or delete it"
                    )
                entries.extend(json.loads(str(shard["entries"])))
                bar.update(len(chunk))
                continue
            targets = []
            for family, seed in chunk:
                targets.append(make_target(family, seed, limits))
                bar.update()
            _write_shard(shard_path, key, targets)
            entries.extend(t.manifest_entry() for t in targets)

    return close_set(out, {**header, "targets": entries})


def _read_manifest(out: Path) -> dict:
    path = out / _MANIFEST
    if not path.is_file():
        raise ValueError(f"{out} holds no {_MANIFEST}; generate_target_set writes one")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read {path}: {exc}") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != "adaptgrasp-target-set":
        raise ValueError(f"{path} is not an adaptgrasp target-set manifest")
    if manifest.get("format_version") != FORMAT_VERSION:
        version = manifest.get("format_version")
        raise ValueError(f"{path} has format version {version}, this code reads {FORMAT_VERSION}")
    return manifest


def load_target_set(out_dir: str | os.PathLike) -> list[Target]:
    """The targets written by generate_target_set, in manifest order.

    A set written without meshes is regenerated from its ids; a volume that differs from the
    manifest's means the shape generator changed since the set was written (ValueError).
    """
    out = Path(out_dir)
    manifest = _read_manifest(out)
    limits = SizeLimits(**{**manifest["limits"], "mass_range": tuple(manifest["limits"]["mass_range"])})
    if manifest["shard_size"] is None:
        targets = [make_target(e["family"], e["seed"], limits) for e in manifest["targets"]]
        for entry, target in zip(manifest["targets"], targets):
            if target.volume != entry["volume"]:
                raise ValueError(
                    f"{out}: {entry['id']} no longer matches its manifest; the shape generator changed"
                )
        return targets
    key = _set_key({name: value for name, value in manifest.items() if name != "targets"})
    targets = []
    for s in range(-(-len(manifest["targets"]) // manifest["shard_size"])):
        shard_path = out / _MESH_DIR / f"shard_{s:05d}.npz"
        shard = _read_shard(shard_path)
        if str(shard.get("key")) != key:
            raise ValueError(f"{shard_path} does not belong to the target set of {out / _MANIFEST}")
        vertex_offsets, face_offsets = shard["vertex_offsets"], shard["face_offsets"]
        for k, entry in enumerate(json.loads(str(shard["entries"]))):
            vertices = shard["vertices"][vertex_offsets[k] : vertex_offsets[k + 1]]
            faces = shard["faces"][face_offsets[k] : face_offsets[k + 1]].astype(np.int32)
            vertices.flags.writeable = False
            faces.flags.writeable = False
            targets.append(
                Target(
                    id=entry["id"],
                    family=entry["family"],
                    seed=entry["seed"],
                    params=entry["params"],
                    vertices=vertices,
                    faces=faces,
                    density=entry["density"],
                    volume=entry["volume"],
                    nominal_mass=entry["nominal_mass"],
                    extents=tuple(entry["extents"]),
                    rest_height=entry["rest_height"],
                )
            )
    return targets
