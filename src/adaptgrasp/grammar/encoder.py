"""The frozen encoder used by RL (issue 3, item 8): one episode's (snapshot, gripper, q, e) -> z_0 and z_C.

`GrammarEncoder` bundles the three trained networks of stage 2 with the input conventions they were trained on:

* E_T, a `VoxelAutoencoder` over the target grid x_T (perceived from the snapshot by default, or privileged from the
  mesh) with side vector [nominal mass normalized to [-1, 1] over `mass_range`] (`target_side`);
* E_G, a `VoxelAutoencoder` over the open gripper's grid (`Gripper.voxels(resolution, gripper_extent)`) with side
  vector the gripper's 6 normalized parameters (`gripper_inputs`);
* AE3, the `FusionAutoencoder`: z_q = A q + c, z_s = tanh(W_s [z_T || z_G (|| e)] + b_s).

Per episode it returns z_0 = [z_q || z_s] (4 + d_s = 32 entries by default) and z_C = [z_q || z_s || e]
(4 + d_s + d_e = 40), float32 numpy arrays. The encoder is frozen: evaluation mode (kept even if a parent module calls
`.train()`), `requires_grad=False` on every parameter, every encode under `torch.no_grad()`, and it hands out numpy
arrays, so nothing a policy does reaches its weights. Training code must build E_T / E_G inputs with `target_side`
and `gripper_inputs` so the two agree.

Artifact folder (`save` / `load`), written atomically (a temporary sibling folder, then a rename):

    weights.pt    torch.save({"format_version", "target", "gripper", "fusion"}): the three state dicts
    config.json   {"format_version", "target", "gripper", "fusion" (the three config dataclasses as dicts), "grid"
                  (VoxelGrid), "fill", "input_mode", "mass_range", "gripper_extent"}
    hash.txt      line 1: sha256 over the bytes of weights.pt followed by those of config.json (the artifact's
                  content hash: `cat weights.pt config.json | sha256sum`); then "<sha256>  weights.pt" and
                  "<sha256>  config.json" (sha256sum format), so a mismatch names the file that changed

Other files in the folder (metrics, figures: `save(..., extras=...)`) are not covered by the hash.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import io
import json
import math
import os
import shutil
import tempfile
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch
from torch import nn

from adaptgrasp.grammar.autoencoders import AutoencoderConfig, VoxelAutoencoder
from adaptgrasp.grammar.fusion import FusionAutoencoder, FusionConfig
from adaptgrasp.grammar.voxels import (
    DEFAULT_FILL,
    FILL_MODES,
    VoxelGrid,
    perceived_centre,
    perceived_voxels,
    privileged_centre,
    privileged_voxels,
    target_input,
)

__all__ = [
    "ARTIFACT_FILES",
    "DEFAULT_GRIPPER_EXTENT",
    "DEFAULT_MASS_RANGE",
    "FORMAT_VERSION",
    "INPUT_MODES",
    "GrammarEncoder",
    "artifact_hash",
    "gripper_inputs",
    "target_side",
]

FORMAT_VERSION = 1
INPUT_MODES = ("perceived", "privileged")
ARTIFACT_FILES = ("weights.pt", "config.json", "hash.txt")
DEFAULT_MASS_RANGE = (0.04, 0.16)
"""objects.SizeLimits().mass_range (kg): the benchmark's nominal masses, mapped to [-1, 1] for E_T."""
DEFAULT_GRIPPER_EXTENT = 0.18
"""Side (m) of the gripper's voxel cube: Gripper.voxels' default."""
UNIT_TOLERANCE = 1e-4
"""|  ||q|| - 1 | above this is refused: q must be the true (unit) start orientation."""


# ------------------------------------------------------------------------------------------------- input conventions


def target_side(nominal_mass: float, mass_range=DEFAULT_MASS_RANGE) -> np.ndarray:
    """E_T's side vector: [2 (m - lo) / (hi - lo) - 1] (float32, (1,)); 0 when lo == hi. Not clipped: a mass outside
    the range extrapolates linearly."""
    _, raw = target_input(np.zeros((1, 1, 1), dtype=bool), nominal_mass)  # validates the mass (finite, > 0)
    lo, hi = float(mass_range[0]), float(mass_range[1])
    value = 0.0 if hi == lo else 2.0 * (float(raw[0]) - lo) / (hi - lo) - 1.0
    return np.array([value], dtype=np.float32)


def gripper_inputs(gripper, resolution: int = 32, extent: float = DEFAULT_GRIPPER_EXTENT):
    """E_G's inputs: (grid (1, r, r, r) float32 of the open gripper, its 6 normalized parameters float32)."""
    if not (hasattr(gripper, "voxels") and hasattr(gripper, "normalized") and hasattr(gripper, "id")):
        raise ValueError(f"gripper must be a sim.grippers.Gripper, got {type(gripper).__name__}")
    grid = np.asarray(gripper.voxels(resolution, extent), dtype=np.float32)[None]
    return grid, np.asarray(gripper.normalized(), dtype=np.float32)


def _check_q(q) -> np.ndarray:
    try:
        q = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"q must be 4 numbers (w, x, y, z), got {q!r}") from None
    if q.shape != (4,):
        raise ValueError(f"q must be a (4,) quaternion (w, x, y, z), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"q must be finite, got {q}")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        raise ValueError(f"q must be a unit quaternion (| ||q|| - 1 | <= {UNIT_TOLERANCE}), got ||q|| = {norm:.6g}")
    # q and -q are the same rotation but z_q = A q + c is not sign-invariant: use the w >= 0 hemisphere, where the
    # benchmark's start orientations (yaw in [-pi, pi]) already lie.
    return -q if q[0] < 0 else q


def _check_e(e, d_e: int) -> np.ndarray:
    try:
        e = np.asarray(e, dtype=np.float32)
    except (TypeError, ValueError):
        raise ValueError(f"e must be {d_e} numbers in [-1, 1], got {e!r}") from None
    if e.shape != (d_e,):
        raise ValueError(f"e must have shape ({d_e},), got {e.shape}")
    if not np.all(np.isfinite(e)) or np.any(np.abs(e) > 1.0):
        raise ValueError(f"e must lie in [-1, 1] (the normalized physics context), got {e}")
    return e


# ------------------------------------------------------------------------------------------------- hashing


def _sha256(*blobs: bytes) -> str:
    digest = hashlib.sha256()
    for blob in blobs:
        digest.update(blob)
    return digest.hexdigest()


def artifact_hash(path) -> str:
    """The content hash of an artifact folder: sha256 over weights.pt's bytes followed by config.json's."""
    folder = Path(path)
    return _sha256(_read(folder, "weights.pt"), _read(folder, "config.json"))


def _read(folder: Path, name: str) -> bytes:
    file = folder / name
    if not folder.is_dir():
        raise FileNotFoundError(f"encoder artifact folder {folder} does not exist (or is not a folder)")
    if not file.is_file():
        raise FileNotFoundError(f"encoder artifact {folder} lacks {name}: not a complete artifact "
                                f"(expected {', '.join(ARTIFACT_FILES)})")
    return file.read_bytes()


# ------------------------------------------------------------------------------------------------- the encoder


class GrammarEncoder(nn.Module):
    """Frozen E_T, E_G and AE3 with their input conventions; see the module docstring.

    Modules passed in are deep-copied (freezing never touches the caller's training modules); None builds a freshly
    initialised one from the default configs (seed torch beforehand for reproducible untrained encoders).
    """

    def __init__(self, target: VoxelAutoencoder | None = None, gripper: VoxelAutoencoder | None = None,
                 fusion: FusionAutoencoder | None = None, *, grid: VoxelGrid | None = None, fill: str = DEFAULT_FILL,
                 input_mode: str = "perceived", mass_range=DEFAULT_MASS_RANGE,
                 gripper_extent: float = DEFAULT_GRIPPER_EXTENT, cache_size: int = 1024):
        super().__init__()
        grid = VoxelGrid() if grid is None else grid
        if not isinstance(grid, VoxelGrid):
            raise TypeError(f"grid must be a VoxelGrid, got {type(grid).__name__}")
        if fill not in FILL_MODES:
            raise ValueError(f"fill must be one of {FILL_MODES}, got {fill!r}")
        if input_mode not in INPUT_MODES:
            raise ValueError(f"input_mode must be one of {INPUT_MODES}, got {input_mode!r}")
        try:
            mass_range = (float(mass_range[0]), float(mass_range[1]))
        except (TypeError, ValueError, IndexError):
            raise ValueError(f"mass_range must be (low, high) in kg, got {mass_range!r}") from None
        if len(mass_range) != 2 or not (math.isfinite(mass_range[0]) and math.isfinite(mass_range[1])
                                        and 0 < mass_range[0] <= mass_range[1]):
            raise ValueError(f"mass_range must satisfy 0 < low <= high (kg), got {mass_range}")
        if not (isinstance(gripper_extent, (int, float)) and math.isfinite(gripper_extent) and gripper_extent > 0):
            raise ValueError(f"gripper_extent must be a finite number > 0 (m), got {gripper_extent!r}")
        if not isinstance(cache_size, int) or cache_size < 0:
            raise ValueError(f"cache_size must be an integer >= 0, got {cache_size!r}")

        target = VoxelAutoencoder(AutoencoderConfig(latent_dim=32, resolution=grid.resolution, side_dim=1)) \
            if target is None else copy.deepcopy(target)
        gripper = VoxelAutoencoder(AutoencoderConfig(latent_dim=8, side_dim=6)) \
            if gripper is None else copy.deepcopy(gripper)
        fusion = FusionAutoencoder(FusionConfig(d_T=target.config.latent_dim, d_G=gripper.config.latent_dim)) \
            if fusion is None else copy.deepcopy(fusion)
        for name, module, kind in (("target", target, VoxelAutoencoder), ("gripper", gripper, VoxelAutoencoder),
                                   ("fusion", fusion, FusionAutoencoder)):
            if not isinstance(module, kind):
                raise TypeError(f"{name} must be a {kind.__name__}, got {type(module).__name__}")
        tc, gc, fc = target.config, gripper.config, fusion.config
        if tc.side_dim != 1:
            raise ValueError(f"the target autoencoder's side vector is [nominal mass]: side_dim must be 1, "
                             f"got {tc.side_dim}")
        if gc.side_dim != 6:
            raise ValueError(f"the gripper autoencoder's side vector is the 6 gripper parameters: side_dim must be 6, "
                             f"got {gc.side_dim}")
        if tc.resolution != grid.resolution:
            raise ValueError(f"the target autoencoder's resolution ({tc.resolution}) must match the grid's "
                             f"({grid.resolution})")
        if fc.d_T != tc.latent_dim or fc.d_G != gc.latent_dim:
            raise ValueError(f"fusion d_T, d_G = ({fc.d_T}, {fc.d_G}) must match the autoencoders' latent sizes "
                             f"({tc.latent_dim}, {gc.latent_dim})")

        self.target, self.gripper, self.fusion = target, gripper, fusion
        self.grid, self.fill, self.input_mode = grid, fill, input_mode
        self.mass_range, self.gripper_extent, self.cache_size = mass_range, float(gripper_extent), cache_size
        self.content_hash: str | None = None
        """The artifact's content hash (set by save and load; None for an encoder never saved)."""
        self._gripper_cache: OrderedDict = OrderedDict()
        self.freeze()

    # ----------------------------------------------------------------------------------------------- freezing
    def freeze(self) -> GrammarEncoder:
        """Evaluation mode and requires_grad=False on every parameter (done at construction and load)."""
        self._frozen = True
        for parameter in self.parameters():
            parameter.requires_grad_(False)
            parameter.grad = None
        super().train(False)
        return self

    def train(self, mode: bool = True) -> GrammarEncoder:
        """A frozen encoder stays in evaluation mode (e.g. when a policy holding it calls .train())."""
        return super().train(False if getattr(self, "_frozen", False) else mode)

    def _apply(self, fn, *args, **kwargs):
        self._gripper_cache = OrderedDict()  # cached codes live on the old device / dtype
        return super()._apply(fn, *args, **kwargs)

    @property
    def d_z0(self) -> int:
        return 4 + self.fusion.config.d_s

    @property
    def d_zC(self) -> int:
        return 4 + self.fusion.config.d_s + self.fusion.config.d_e

    # ----------------------------------------------------------------------------------------------- encoding
    def _tensor(self, array) -> torch.Tensor:
        parameter = self.fusion.A
        return torch.as_tensor(np.asarray(array), dtype=parameter.dtype, device=parameter.device)

    def gripper_code(self, gripper) -> torch.Tensor:
        """z_G (1, d_G) of a gripper, from an LRU cache keyed by the gripper (its id, parameters and ranges: the
        code is a pure function of them)."""
        try:
            hash(gripper)
            key = gripper
        except TypeError:  # not hashable: encode it every time
            key = None
        if key is not None and key in self._gripper_cache:
            self._gripper_cache.move_to_end(key)
            return self._gripper_cache[key]
        grid, params = gripper_inputs(gripper, self.gripper.config.resolution, self.gripper_extent)
        with torch.no_grad():
            z_G = self.gripper.encode(self._tensor(grid[None]), self._tensor(params[None]))
        if key is not None and self.cache_size:
            self._gripper_cache[key] = z_G
            while len(self._gripper_cache) > self.cache_size:
                self._gripper_cache.popitem(last=False)
        return z_G

    def encode_voxels(self, occupancy, nominal_mass: float, gripper, q, e) -> dict[str, np.ndarray]:
        """The codes from a ready target grid (r, r, r) (in this encoder's input mode's frame, see encode_env)."""
        return self._encode(occupancy, nominal_mass, gripper, _check_q(q), _check_e(e, self.fusion.config.d_e))

    def _encode(self, occupancy, nominal_mass: float, gripper, q: np.ndarray, e: np.ndarray) -> dict[str, np.ndarray]:
        x_T, _ = target_input(occupancy, nominal_mass)
        r = self.grid.resolution
        if x_T.shape != (1, r, r, r):
            raise ValueError(f"occupancy must have shape ({r}, {r}, {r}), got {x_T.shape[1:]}")
        side = target_side(nominal_mass, self.mass_range)
        with torch.inference_mode():  # cheaper than no_grad (no version counters); the codes leave as numpy
            z_T = self.target.encode(self._tensor(x_T[None]), self._tensor(side[None]))
            z_G = self.gripper_code(gripper)
            z_q, z_s = self.fusion.encode(z_T, z_G, self._tensor(q[None]), self._tensor(e[None]))
            z_0 = torch.cat([z_q, z_s], dim=-1)[0].cpu().numpy().astype(np.float32, copy=False)
        return {
            "z_0": z_0,
            "z_C": np.concatenate([z_0, e]),
            "z_T": z_T[0].cpu().numpy().astype(np.float32, copy=False),
            "z_G": z_G[0].cpu().numpy().astype(np.float32, copy=True),  # a copy: never a view of the cache
        }

    def encode_episode(self, snapshot, gripper, q, e, nominal_mass: float) -> dict[str, np.ndarray]:
        """{"z_0": (4 + d_s,), "z_C": (4 + d_s + d_e,) = [z_0 || e], "z_T": (d_T,), "z_G": (d_G,)}, float32.

        snapshot: env.reset()'s info["snapshot"] (or a Snapshot); gripper: a Gripper; q: the (unit, (w, x, y, z))
        start orientation; e: the (d_e,) context in [-1, 1]; nominal_mass: the target's nominal mass (kg).
        Perceived mode only (a snapshot holds no mesh): use encode_env for a privileged encoder. Raises
        voxels.EmptyObservationError (a ValueError) when the snapshot shows no pixel of the target.
        """
        if self.input_mode != "perceived":
            raise ValueError(f"encode_episode builds the perceived grid from the snapshot; this encoder's input_mode "
                             f"is {self.input_mode!r}: use encode_env (or encode_voxels)")
        q, e = _check_q(q), _check_e(e, self.fusion.config.d_e)  # argument errors before the voxelization
        occupancy = perceived_voxels(snapshot, self.grid, fill=self.fill)
        return self._encode(occupancy, nominal_mass, gripper, q, e)

    def encode_env(self, env, info: dict) -> dict[str, np.ndarray]:
        """encode_episode for a GraspLiftEnv right after reset: info["snapshot"], env.gripper, info["q0"], info["e"],
        env.target.nominal_mass.

        Privileged mode voxelizes the mesh (`privileged_voxels`) centred on the snapshot's perceived centre, the frame
        of the dataset's completion targets ("full"); without a snapshot, or with the target hidden in it, it falls
        back to the mesh's own reference point (`privileged_centre`, ~3 mm away on average).
        """
        for key in ("q0", "e"):
            if key not in info:
                raise ValueError(f"info lacks {key!r}: pass the info dict returned by env.reset()")
        snapshot = info.get("snapshot")
        if self.input_mode == "perceived":
            if snapshot is None:
                raise ValueError("perceived mode needs info['snapshot']: the environment rendered none "
                                 "(TaskConfig.snapshot=False)")
            return self.encode_episode(snapshot, env.gripper, info["q0"], info["e"], float(env.target.nominal_mass))
        q, e = _check_q(info["q0"]), _check_e(info["e"], self.fusion.config.d_e)
        centre = None
        if snapshot is not None:
            try:
                centre = perceived_centre(snapshot, self.grid)
            except ValueError:  # EmptyObservationError: the target is hidden in the snapshot
                centre = None
        if centre is None:
            centre = privileged_centre(env, self.grid)
        occupancy = privileged_voxels(env, self.grid, centre=centre)
        return self._encode(occupancy, float(env.target.nominal_mass), env.gripper, q, e)

    def forward(self, *args, **kwargs):
        return self.encode_episode(*args, **kwargs)

    # ----------------------------------------------------------------------------------------------- artifacts
    def config_dict(self) -> dict:
        """The resolved configuration written to config.json."""
        return {
            "format_version": FORMAT_VERSION,
            "target": dataclasses.asdict(self.target.config),
            "gripper": dataclasses.asdict(self.gripper.config),
            "fusion": dataclasses.asdict(self.fusion.config),
            "grid": dataclasses.asdict(self.grid),
            "fill": self.fill,
            "input_mode": self.input_mode,
            "mass_range": list(self.mass_range),
            "gripper_extent": self.gripper_extent,
        }

    def save(self, path, *, overwrite: bool = False, extras: dict | None = None) -> str:
        """Write the artifact folder at `path` atomically and return its content hash.

        Refuses an existing path (ValueError naming it) unless overwrite=True, which replaces only an existing
        artifact folder (one holding config.json) or an empty folder. extras: {file name: str or bytes} written into
        the folder too (metrics, figures), outside the hash.
        """
        folder = Path(path)
        if folder.exists() or folder.is_symlink():
            if not overwrite:
                raise ValueError(f"encoder artifact {folder} already exists; pass overwrite=True to replace it")
            if not folder.is_dir() or not ((folder / "config.json").is_file() or not any(folder.iterdir())):
                raise ValueError(f"{folder} exists and is not an encoder artifact folder; refusing to replace it")
        for name in extras or {}:
            if name in ARTIFACT_FILES or Path(name).name != name or name in ("", ".", ".."):
                raise ValueError(f"extras: {name!r} must be a plain file name other than {ARTIFACT_FILES}")

        buffer = io.BytesIO()
        torch.save({"format_version": FORMAT_VERSION, "target": self.target.state_dict(),
                    "gripper": self.gripper.state_dict(), "fusion": self.fusion.state_dict()}, buffer)
        weights = buffer.getvalue()
        config = (json.dumps(self.config_dict(), indent=1, sort_keys=True) + "\n").encode()
        digest = _sha256(weights, config)
        hashes = f"{digest}\n{_sha256(weights)}  weights.pt\n{_sha256(config)}  config.json\n".encode()

        folder.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.tmp-", dir=folder.parent))
        try:
            files = {"weights.pt": weights, "config.json": config, "hash.txt": hashes}
            for name, content in (extras or {}).items():
                files[name] = content.encode() if isinstance(content, str) else bytes(content)
            for name, content in files.items():
                with open(tmp / name, "wb") as handle:
                    handle.write(content)
                    handle.flush()
                    os.fsync(handle.fileno())
            os.chmod(tmp, 0o755)  # mkdtemp makes it 0o700
            if folder.exists():
                # A folder cannot be renamed over a non-empty one: move the old one aside, then swap.
                old = Path(tempfile.mkdtemp(prefix=f".{folder.name}.old-", dir=folder.parent))
                os.replace(folder, old / folder.name)
                os.replace(tmp, folder)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, folder)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
        self.content_hash = digest
        return digest

    @classmethod
    def load(cls, path, *, cache_size: int = 1024) -> GrammarEncoder:
        """A frozen encoder from an artifact folder; ValueError when the files do not match hash.txt (naming the
        file), FileNotFoundError when the folder or one of its files is missing."""
        folder = Path(path)
        weights, config_bytes = _read(folder, "weights.pt"), _read(folder, "config.json")
        lines = _read(folder, "hash.txt").decode(errors="replace").split()
        expected = dict(zip(lines[2::2], lines[1::2]))  # file name -> sha256, from the "<sha256>  <name>" lines
        for name, blob in (("weights.pt", weights), ("config.json", config_bytes)):
            if name in expected and expected[name] != _sha256(blob):
                raise ValueError(f"encoder artifact {folder}: {name} does not match hash.txt (modified or corrupted)")
        digest = _sha256(weights, config_bytes)
        if not lines or lines[0] != digest:
            raise ValueError(f"encoder artifact {folder}: weights.pt + config.json hash to {digest}, hash.txt says "
                             f"{lines[0] if lines else 'nothing'} (modified or corrupted)")

        try:
            config = json.loads(config_bytes)
        except json.JSONDecodeError as error:
            raise ValueError(f"encoder artifact {folder}: config.json is not valid JSON ({error})") from None
        if config.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"encoder artifact {folder}: format_version {config.get('format_version')!r}, this code "
                             f"reads {FORMAT_VERSION}")
        try:
            target = VoxelAutoencoder(AutoencoderConfig(**config["target"]))
            gripper = VoxelAutoencoder(AutoencoderConfig(**config["gripper"]))
            fusion = FusionAutoencoder(FusionConfig(**config["fusion"]))
            grid = VoxelGrid(**config["grid"])
            options = {k: config[k] for k in ("fill", "input_mode", "mass_range", "gripper_extent")}
        except (KeyError, TypeError) as error:
            raise ValueError(f"encoder artifact {folder}: config.json is incomplete or has unknown fields "
                             f"({error})") from None
        state = torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True)
        for name, module in (("target", target), ("gripper", gripper), ("fusion", fusion)):
            if name not in state:
                raise ValueError(f"encoder artifact {folder}: weights.pt lacks the {name} state dict")
            module.load_state_dict(state[name])
        encoder = cls(target, gripper, fusion, grid=grid, cache_size=cache_size, **options)
        encoder.content_hash = digest
        return encoder
