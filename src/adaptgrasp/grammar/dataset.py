"""Grammarization datasets drawn from the benchmark: one sample per reset episode.

Each sample holds what the frozen encoder will see at the start of an RL episode (the perceived target grid from
the one-shot snapshot, the target's nominal mass, the gripper id, the start orientation q and the context e) and
the training target of shape completion (the solid mesh voxelized in the same, perceived, frame). Splits keep
held-out objects (unseen seeds and unseen families) and held-out grippers apart from training. Samples are written
in compressed shards, then the manifest: an interrupted build resumes at the first missing shard.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from adaptgrasp.checks import require_ints
from adaptgrasp.files import close_set, open_set, write_atomic
from adaptgrasp.grammar.voxels import (
    DEFAULT_FILL,
    EmptyObservationError,
    VoxelGrid,
    perceived_centre,
    perceived_voxels,
    privileged_voxels,
)

FORMAT_VERSION = 1
SPLITS = ("train", "held_out_objects", "held_out_grippers")
HELD_OUT_OBJECT_SEEDS = (10_000, 10_200)
"""Object seeds no training pool uses (the benchmark trains on seeds 0..199)."""


@dataclass(frozen=True)
class DatasetConfig:
    """How many episodes, and how each becomes a sample."""

    episodes: int = 3000
    """Training samples."""
    held_out_episodes: int = 300
    """Samples in each held-out split."""
    grid: VoxelGrid = field(default_factory=VoxelGrid)
    fill: str = DEFAULT_FILL
    """Perceived-grid fill ('none', 'down', 'hull'; see voxels.perceived_voxels)."""
    start_yaw: float = math.pi
    """Gripper start yaw range +-start_yaw, so the orientation q carries information."""
    seed: int = 0
    shard_size: int = 500
    task: str = "adaptgrasp/GraspLift-v0"
    """The task whose episodes are drawn (`adaptgrasp.sim.tasks.TASK_IDS`); its context e is what the fusion model
    with e reads, so a latent policy on a task needs a grammar fit on that task."""
    families: tuple[str, ...] = ()
    """Target families of the training split (`sim.objects.FAMILIES`); empty: the task's training families. The
    held-out objects are unseen seeds of these and the held-out families, so each family's IoU is measured."""

    def __post_init__(self):
        from adaptgrasp.sim.tasks import task_config

        task_config(self.task, "dataset.task")
        from adaptgrasp.sim.objects import FAMILIES

        object.__setattr__(self, "families", tuple(self.families))
        unknown = [f for f in self.families if f not in FAMILIES]
        if unknown:
            raise ValueError(f"dataset.families {unknown}: accepted {list(FAMILIES)}")
        require_ints("dataset", self, dict.fromkeys(("episodes", "held_out_episodes", "shard_size"), 1))
        if self.fill not in ("none", "down", "hull"):
            raise ValueError(f"dataset.fill must be 'none', 'down' or 'hull', got {self.fill!r}")
        if not 0 <= self.start_yaw <= math.pi:
            raise ValueError(f"dataset.start_yaw must lie in [0, pi], got {self.start_yaw}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        # Sets written before these fields existed (GraspLift-v0's, its training families) stay valid.
        if d["task"] == DatasetConfig.task:
            del d["task"]
        if not d["families"]:
            del d["families"]
        return {**d, "format_version": FORMAT_VERSION}


def split_env_kwargs(split: str, config: DatasetConfig) -> dict:
    """TaskConfig fields of each split's episodes (physics randomized as in training, snapshot on)."""
    from adaptgrasp.sim.grippers import held_out_ids
    from adaptgrasp.sim.objects import FAMILIES, HELD_OUT_FAMILIES, TRAIN_FAMILIES

    kwargs = {"start_yaw": config.start_yaw, "snapshot": True}
    if split == "train":
        return {**kwargs, "object_families": config.families} if config.families else kwargs
    if split == "held_out_objects":  # unseen seeds of the training and the held-out families (in FAMILIES order)
        trained = config.families or TRAIN_FAMILIES
        families = tuple(f for f in FAMILIES if f in trained or f in HELD_OUT_FAMILIES)
        return {**kwargs, "object_families": families, "object_seeds": HELD_OUT_OBJECT_SEEDS}
    if split == "held_out_grippers":
        return {**kwargs, "gripper_ids": tuple(held_out_ids(100))}
    raise ValueError(f"split must be one of {list(SPLITS)}, got {split!r}")


def _split_seed(split: str, config: DatasetConfig) -> int:
    # Disjoint episode seeds per split, so no episode (and no snapshot) appears in two splits.
    return config.seed * 1_000_003 + 100_000_000 * SPLITS.index(split)


def sample_episode(env, info: dict, config: DatasetConfig) -> dict:
    """One sample from an environment right after reset."""
    grid = config.grid
    snapshot = info["snapshot"]
    centre = perceived_centre(snapshot, grid)
    return {
        "perceived": perceived_voxels(snapshot, grid, fill=config.fill, centre=centre),
        "full": privileged_voxels(env, grid, centre=centre),
        "mass": float(env.target.nominal_mass),
        "gripper_id": int(env.gripper.id),
        "q": np.asarray(info["q0"], dtype=np.float32),
        "e": np.asarray(info["e"], dtype=np.float32),
        "object_id": info["object_id"],
    }


def _write_shard(path: Path, samples: list[dict], skipped: int) -> None:
    write_atomic(path, lambda f: np.savez_compressed(
        f,
        skipped=np.array(skipped),
        perceived=np.packbits(np.stack([s["perceived"] for s in samples]), axis=-1),
        full=np.packbits(np.stack([s["full"] for s in samples]), axis=-1),
        mass=np.array([s["mass"] for s in samples], dtype=np.float32),
        gripper_id=np.array([s["gripper_id"] for s in samples], dtype=np.int64),
        q=np.stack([s["q"] for s in samples]),
        e=np.stack([s["e"] for s in samples]),
        object_id=np.array([s["object_id"] for s in samples]),
    ), "wb")


def build_split(out_dir, split: str, config: DatasetConfig = DatasetConfig(), progress: bool = True) -> dict:
    """Write one split's shards and manifest under out_dir/split; resumable; refuses a different existing set."""
    from tqdm import tqdm

    from adaptgrasp.sim.task import GraspLiftEnv
    from adaptgrasp.sim.tasks import task_config

    env_kwargs = split_env_kwargs(split, config)  # validates the split name before anything is written
    n = config.episodes if split == "train" else config.held_out_episodes
    folder = Path(out_dir) / split
    header = {"split": split, "samples": n, "config": config.to_dict()}
    existing = open_set(folder, header, "dataset")
    if existing is not None:
        return existing

    env = GraspLiftEnv(task_config(config.task), **env_kwargs)
    shards, skipped, episode = [], 0, 0
    base = _split_seed(split, config)
    bar = tqdm(total=n, disable=not progress, desc=f"dataset[{split}]", unit="sample")
    for index, start in enumerate(range(0, n, config.shard_size)):
        size = min(config.shard_size, n - start)
        path = folder / f"shard_{index:05d}.npz"
        # Each shard owns a fixed block of episode seeds, so a resumed build draws exactly what it would have.
        episode = base + 10 * start
        if path.exists():
            with np.load(path) as shard:
                skipped += int(shard["skipped"])
            shards.append(path.name)
            bar.update(size)
            continue
        samples, shard_skipped = [], 0
        while len(samples) < size:
            _, info = env.reset(seed=episode)
            episode += 1
            try:
                samples.append(sample_episode(env, info, config))
            except EmptyObservationError:  # the target hidden behind the gripper: no snapshot of it to learn from
                shard_skipped += 1
                continue
            bar.update()
        _write_shard(path, samples, shard_skipped)
        skipped += shard_skipped
        shards.append(path.name)
    bar.close()
    env.close()
    return close_set(folder, {**header, "shards": shards, "skipped_hidden_targets": skipped})


def load_split(out_dir, split: str) -> dict[str, np.ndarray]:
    """All samples of a split as arrays (voxel grids unpacked to bool)."""
    folder = Path(out_dir) / split
    manifest_path = folder / "manifest.json"
    if not manifest_path.exists():
        raise ValueError(f"{folder} holds no complete dataset split (no manifest.json); build it first")
    manifest = json.loads(manifest_path.read_text())
    r = manifest["config"]["grid"]["resolution"]
    parts: dict[str, list] = {}
    for name in manifest["shards"]:
        with np.load(folder / name) as shard:
            for key in shard.files:
                if key == "skipped":
                    continue
                value = shard[key]
                if key in ("perceived", "full"):
                    value = np.unpackbits(value, axis=-1)[..., :r].astype(bool)
                parts.setdefault(key, []).append(value)
    return {key: np.concatenate(values) for key, values in parts.items()}


def content_hash(out_dir) -> str:
    """sha256 over every split's manifest and shard bytes: names a dataset in artifact metadata."""
    digest = hashlib.sha256()
    for split in SPLITS:
        folder = Path(out_dir) / split
        if not (folder / "manifest.json").exists():
            continue
        digest.update((folder / "manifest.json").read_bytes())
        for name in json.loads((folder / "manifest.json").read_text())["shards"]:
            digest.update((folder / name).read_bytes())
    return digest.hexdigest()
