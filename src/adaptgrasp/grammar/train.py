"""Staged grammarization training (paper Algorithm 1, stages 1-2): `adaptgrasp grammar fit`.

Stage 1 trains the target autoencoders (every latent size x input mode; the perceived one completes the full shape)
and the gripper autoencoder; stage 2 freezes them and trains two fusion autoencoders (e injected, for latent+env;
without e, for latent-only) with the InfoNCE hinge, alternating critic and encoder updates. Every unit of work
checkpoints atomically and is skipped once done, so an interrupted fit resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import json
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from adaptgrasp.checks import require_ints
from adaptgrasp.files import write_atomic, write_json
from adaptgrasp.grammar.autoencoders import (
    LATENT_SIZES,
    AutoencoderConfig,
    VoxelAutoencoder,
    iou,
    reconstruction_loss,
)
from adaptgrasp.grammar.dataset import (
    SPLITS,
    DatasetConfig,
    build_split,
    content_hash,
    load_split,
)
from adaptgrasp.grammar.encoder import GrammarEncoder, gripper_inputs, target_side
from adaptgrasp.grammar.fusion import FusionAutoencoder, FusionConfig, ae3_loss
from adaptgrasp.grammar.mutual_info import MIRegularizer
from adaptgrasp.grammar.quaternion import geodesic, project

INPUT_MODES = ("perceived", "privileged")


@dataclass(frozen=True)
class FitConfig:
    """Everything `grammar fit` trains, and how long."""

    data: DatasetConfig = field(default_factory=DatasetConfig)
    target_latents: tuple[int, ...] = LATENT_SIZES
    """Target latent sizes d_T trained (the paper's figure shows 8, 16, 32; the encoder uses the largest)."""
    input_modes: tuple[str, ...] = INPUT_MODES
    target_steps: int = 1000
    gripper_steps: int = 300
    fusion_steps: int = 4000
    """Fusion steps per model (batch 4 x batch_size); ~110 s each here. With the lambdas at 10, 4,000 cosine-decayed
    steps bring held-out e RMSE to ~0.03 and q to ~1 degree (1,500 constant-rate steps at lambda 1: 0.09, 2.8)."""
    lambda_q: float = 10.0
    lambda_E: float = 10.0
    batch_size: int = 32
    width: int = 8
    """First-layer channels of the 3-D autoencoders (0.19 s per 32-sample step at 32^3 on 2 CPU cores)."""
    gripper_latent: int = 8
    n_train_grippers: int = 100
    lr: float = 1e-3
    mi_temperature: float = 1.0
    mi_i_max: float = 0.1
    mi_beta: float = 1.0
    critic_steps: int = 5
    checkpoint_every: int = 200
    seed: int = 0

    def __post_init__(self):
        require_ints("fit", self, dict.fromkeys(("target_steps", "gripper_steps", "fusion_steps", "batch_size", "width",
                                                 "gripper_latent", "n_train_grippers", "critic_steps",
                                                 "checkpoint_every"), 1))
        if not self.target_latents or any(d < 1 for d in self.target_latents):
            raise ValueError(f"fit.target_latents must be positive sizes, got {self.target_latents!r}")
        if not self.input_modes or any(m not in INPUT_MODES for m in self.input_modes):
            raise ValueError(f"fit.input_modes must be a non-empty subset of {INPUT_MODES}, got {self.input_modes!r}")
        if "perceived" not in self.input_modes:
            raise ValueError("fit.input_modes must include 'perceived': the frozen encoder reads the snapshot")
        if not (self.lr > 0 and self.mi_temperature > 0 and self.mi_beta >= 0 and self.mi_i_max >= 0):
            raise ValueError("fit.lr and fit.mi_temperature must be > 0; fit.mi_beta and fit.mi_i_max >= 0")
        if not (self.lambda_q >= 0 and self.lambda_E >= 0):
            raise ValueError(f"fit.lambda_q and fit.lambda_E must be >= 0, got {self.lambda_q!r}, {self.lambda_E!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["data"] = {k: v for k, v in self.data.to_dict().items() if k != "format_version"}  # as fits before it
        return d


def _save_atomic(obj, path: Path) -> None:
    write_atomic(path, lambda f: torch.save(obj, f), "wb")


class _Run:
    """Output folder, TensorBoard writer and progress reporting shared by the stages."""

    def __init__(self, out: Path, progress: bool):
        from torch.utils.tensorboard import SummaryWriter

        self.out, self.progress = out, progress
        (out / "checkpoints").mkdir(parents=True, exist_ok=True)
        self.writer = SummaryWriter(str(out / "tensorboard"))

    def bar(self, total: int, initial: int, desc: str):
        from tqdm import tqdm

        return tqdm(total=total, initial=initial, disable=not self.progress, desc=desc, unit="step")


def _train_autoencoder(run: _Run, name: str, model: VoxelAutoencoder, inputs, targets, sides, steps: int,
                       config: FitConfig, eval_fn) -> dict:
    """Train one voxel autoencoder with checkpoints every `checkpoint_every` steps; returns its metrics."""
    done_path = run.out / "checkpoints" / f"{name}.done.pt"
    if done_path.exists():
        state = torch.load(done_path, weights_only=False)
        model.load_state_dict(state["model"])
        return state["metrics"]
    path = run.out / "checkpoints" / f"{name}.pt"
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    rng = np.random.default_rng([config.seed, zlib.crc32(name.encode())])
    step, losses, wall = 0, [], 0.0
    if path.exists():  # resume mid-stage
        state = torch.load(path, weights_only=False)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        step, losses, rng.bit_generator.state = state["step"], state["losses"], state["rng"]
        wall = state.get("wall_s", 0.0)
    started = time.perf_counter() - wall  # stage wall time, summed over resumed runs
    bar = run.bar(steps, step, name)
    n = len(inputs)
    while step < steps:
        index = rng.integers(n, size=min(config.batch_size, n))
        x = torch.from_numpy(inputs[index].astype(np.float32))[:, None]
        y = torch.from_numpy(targets[index].astype(np.float32))[:, None]
        side = torch.from_numpy(sides[index])
        _, logits, side_hat = model(x, side)
        loss = reconstruction_loss(logits, y, side_hat, side)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        step += 1
        losses.append(loss.item())
        run.writer.add_scalar(f"{name}/loss", losses[-1], step)
        bar.update()
        if step % config.checkpoint_every == 0 or step == steps:
            _save_atomic({"model": model.state_dict(), "optimizer": optimizer.state_dict(), "step": step,
                          "losses": losses, "rng": rng.bit_generator.state,
                          "wall_s": time.perf_counter() - started}, path)
    bar.close()
    calibration = rng.choice(n, size=min(256, n), replace=False)
    threshold = model.calibrate_threshold(
        torch.from_numpy(inputs[calibration].astype(np.float32))[:, None], torch.from_numpy(sides[calibration]),
        torch.from_numpy(targets[calibration].astype(np.float32))[:, None])
    metrics = {"final_loss": float(np.mean(losses[-20:])), "threshold": threshold, **eval_fn(model),
               "wall_s": time.perf_counter() - started, "losses": losses}
    for key, value in metrics.items():
        if isinstance(value, float):
            run.writer.add_scalar(f"{name}/{key}", value, step)
    _save_atomic({"model": model.state_dict(), "metrics": metrics}, done_path)
    return metrics


@torch.no_grad()
def _held_out_ious(model: VoxelAutoencoder, inputs, targets, sides) -> torch.Tensor:
    """Per-sample IoU of the reconstruction of `targets` from `inputs`."""
    model.eval()
    scores = []
    for start in range(0, len(inputs), 64):
        x = torch.from_numpy(inputs[start:start + 64].astype(np.float32))[:, None]
        y = torch.from_numpy(targets[start:start + 64].astype(np.float32))[:, None]
        z = model.encode(x, torch.from_numpy(sides[start:start + 64]))
        logits, _ = model.decode(z)
        scores.append(iou(logits, y, float(model.threshold)))
    model.train()
    return torch.cat(scores)


def _held_out_iou(model: VoxelAutoencoder, inputs, targets, sides) -> float:
    return float(_held_out_ious(model, inputs, targets, sides).mean())


def _target_metrics(model: VoxelAutoencoder, held: dict, source: str, sides) -> dict:
    """Held-out IoU of a target autoencoder, overall and per target family."""
    scores = _held_out_ious(model, held[source], held["full"], sides).numpy()
    families = np.array([str(i).split("/", 1)[0] for i in held["object_id"]])
    return {"held_out_iou": float(scores.mean()),
            "held_out_iou_by_family": {f: round(float(scores[families == f].mean()), 4)
                                       for f in dict.fromkeys(families)}}


def mean_shape_iou(train_targets: np.ndarray, held_targets: np.ndarray) -> float:
    """The baseline a target autoencoder must beat: the IoU of one shape for every held-out target, the voxels
    occupied in at least half of the training targets."""
    mean_shape = torch.from_numpy(train_targets.astype(np.float32).mean(0) >= 0.5)
    held = torch.from_numpy(held_targets > 0.5)
    intersection = (held & mean_shape).flatten(1).sum(1).float()
    union = (held | mean_shape).flatten(1).sum(1).float()
    return float(torch.where(union > 0, intersection / union.clamp(min=1.0), torch.ones_like(union)).mean())


@torch.no_grad()
def _codes(model: VoxelAutoencoder, inputs, sides) -> torch.Tensor:
    model.eval()
    out = [model.encode(torch.from_numpy(inputs[s:s + 128].astype(np.float32))[:, None],
                        torch.from_numpy(sides[s:s + 128])) for s in range(0, len(inputs), 128)]
    return torch.cat(out)


def _held_out_infonce(fusion: FusionAutoencoder, train: dict, held: dict, config: FitConfig, steps: int = 300) -> float:
    """I_NCE between z_q and [z_s || e] measured honestly: a fresh critic trained on fresh training batches, the
    estimate taken on held-out batches (a critic scored on its own training batches memorizes pairs)."""
    torch.manual_seed(config.seed + 1)
    with torch.no_grad():
        codes = {}
        for split, data in (("train", train), ("held", held)):
            z_q, z_s = fusion.encode(data["z_T"], data["z_G"], data["q"], data["e"])
            codes[split] = (z_q, torch.cat([z_s, data["e"]], dim=-1))
    mi = MIRegularizer(4, codes["train"][1].shape[1], temperature=config.mi_temperature, i_max=config.mi_i_max,
                       beta=config.mi_beta, critic_steps=1)
    rng = np.random.default_rng([config.seed, 11])
    batch = min(4 * config.batch_size, len(codes["held"][0]))
    for _ in range(steps):
        index = torch.from_numpy(rng.integers(len(codes["train"][0]), size=batch))
        mi.critic_step(codes["train"][0][index], codes["train"][1][index])
    estimates = []
    for _ in range(20):
        index = torch.from_numpy(rng.choice(len(codes["held"][0]), size=batch, replace=False))
        estimates.append(float(mi.estimate(codes["held"][0][index], codes["held"][1][index])))
    return float(np.mean(estimates))


def _reconstruction_errors(fusion: FusionAutoencoder, held: dict) -> dict:
    """e RMSE and mean orientation error (degrees) of a fusion model's reconstructions of held-out samples, and the
    e RMSE of predicting e = 0 (the baseline: ~0.58 for e uniform in [-1, 1])."""
    with torch.no_grad():
        _, _, out = fusion(held["z_T"], held["z_G"], held["q"], held["e"])
    return {"e_rmse": float(torch.sqrt(((out["e"] - held["e"]) ** 2).mean())),
            "e_rmse_of_zero": float(torch.sqrt((held["e"] ** 2).mean())),
            "q_error_deg": float(torch.rad2deg(geodesic(project(out["q"], held["q"]), held["q"])).mean())}


def _train_fusion(run: _Run, name: str, fusion: FusionAutoencoder, train: dict, held: dict, config: FitConfig):
    done_path = run.out / "checkpoints" / f"{name}.done.pt"
    if done_path.exists():
        state = torch.load(done_path, weights_only=False)
        fusion.load_state_dict(state["model"])
        return state["metrics"]
    torch.manual_seed(config.seed)
    d_e = fusion.config.d_e
    mi = MIRegularizer(4, fusion.config.d_s + d_e, temperature=config.mi_temperature, i_max=config.mi_i_max,
                       beta=config.mi_beta, critic_steps=config.critic_steps)
    optimizer = torch.optim.Adam(fusion.parameters(), lr=config.lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, config.fusion_steps)
    started = time.perf_counter()
    i_nce_before = _held_out_infonce(fusion, train, held, config)
    rng = np.random.default_rng([config.seed, 7])
    n = len(train["z_T"])
    i_nce = []
    bar = run.bar(config.fusion_steps, 0, name)
    for step in range(1, config.fusion_steps + 1):
        index = torch.from_numpy(rng.integers(n, size=min(4 * config.batch_size, n)))
        z_T, z_G, q, e = (train[k][index] for k in ("z_T", "z_G", "q", "e"))
        z_q, z_s = fusion.encode(z_T, z_G, q, e)
        s_tilde = torch.cat([z_s, e], dim=-1)
        estimate = mi.critic_step(z_q.detach(), s_tilde.detach())  # Algorithm 1 line 6: the critic's turn
        loss, terms = ae3_loss(fusion, z_T, z_G, q, e)
        z_q, z_s = fusion.encode(z_T, z_G, q, e)
        loss = loss + mi.penalty(z_q, torch.cat([z_s, e], dim=-1))  # line 7: the encoder's, critic frozen
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
        i_nce.append(float(estimate))
        for key, value in terms.items():
            run.writer.add_scalar(f"{name}/{key}", value, step)
        run.writer.add_scalar(f"{name}/I_nce", float(estimate), step)
        bar.update()
    bar.close()
    metrics = {**_reconstruction_errors(fusion, held),
               "I_nce_held_out_before": i_nce_before,
               "I_nce_held_out_after": _held_out_infonce(fusion, train, held, config),
               "I_nce_training_critic_final": float(np.mean(i_nce[-20:])), "condition_A": fusion.condition_number(),
               "wall_s": time.perf_counter() - started,
               "I_nce": i_nce}
    _save_atomic({"model": fusion.state_dict(), "metrics": metrics}, done_path)
    return metrics


def fit(out_dir, config: FitConfig = FitConfig(), progress: bool = True) -> dict:
    """Build the datasets if missing, run stages 1-2, write the artifacts; resumable. Returns the metrics."""
    out = Path(out_dir)
    config_path = out / "fit_config.json"
    if config_path.exists() and json.loads(config_path.read_text()) != json.loads(json.dumps(config.to_dict())):
        raise ValueError(f"{out} holds a fit with a different configuration; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    write_json(config_path, config.to_dict())
    torch.manual_seed(config.seed)
    started = time.perf_counter()
    run = _Run(out, progress)

    data_dir = out / "data"
    for split in SPLITS:
        build_split(data_dir, split, config.data, progress)
    train, held_objects, held_grippers = (load_split(data_dir, s) for s in SPLITS)
    sides = {k: np.stack([target_side(m) for m in d["mass"]]) for k, d in
             (("train", train), ("held", held_objects))}
    r = config.data.grid.resolution

    # Stage 1: target autoencoders (latent size x input mode) and the gripper autoencoder.
    metrics: dict = {"targets": {}, "dataset_hash": content_hash(data_dir)}
    targets = {}
    for mode in config.input_modes:
        source = "perceived" if mode == "perceived" else "full"
        for latent in config.target_latents:
            name = f"target_{mode}_{latent}"
            model = VoxelAutoencoder(AutoencoderConfig(latent_dim=latent, resolution=r, side_dim=1, width=config.width))
            m = _train_autoencoder(
                run, name, model, train[source], train["full"], sides["train"], config.target_steps, config,
                lambda mdl, s=source: _target_metrics(mdl, held_objects, s, sides["held"]),
            )
            metrics["targets"][name] = {k: v for k, v in m.items() if k != "losses"}
            metrics["targets"][name]["mean_shape_iou"] = mean_shape_iou(train["full"], held_objects["full"])
            targets[name] = (model, m["losses"])

    from adaptgrasp.sim.grippers import held_out_ids, make_gripper

    def gripper_set(ids):
        grids, params = zip(*(gripper_inputs(make_gripper(i), r) for i in ids))
        return np.concatenate(grids), np.stack(params)

    g_train, g_train_params = gripper_set(range(config.n_train_grippers))
    g_held, g_held_params = gripper_set(held_out_ids(50))
    gripper = VoxelAutoencoder(AutoencoderConfig(latent_dim=config.gripper_latent, resolution=r, side_dim=6,
                                                 width=config.width))
    gm = _train_autoencoder(run, "gripper", gripper, g_train, g_train, g_train_params, config.gripper_steps, config,
                            lambda mdl: {"held_out_iou": _held_out_iou(mdl, g_held, g_held, g_held_params)})
    metrics["gripper"] = {k: v for k, v in gm.items() if k != "losses"}

    # Stage 2: frozen codes -> two fusion models.
    d_T = max(config.target_latents)
    target = targets[f"target_perceived_{d_T}"][0]
    gripper_codes = {}

    def fusion_inputs(data):
        ids = [int(i) for i in data["gripper_id"]]
        for i in set(ids) - set(gripper_codes):
            grid, params = gripper_inputs(make_gripper(i), r)
            gripper_codes[i] = _codes(gripper, grid, params[None])[0]
        side = np.stack([target_side(m) for m in data["mass"]])
        q = torch.from_numpy(data["q"]).float()
        q = torch.where(q[:, :1] < 0, -q, q)  # the encoder's sign convention
        return {"z_T": _codes(target, data["perceived"], side), "z_G": torch.stack([gripper_codes[i] for i in ids]),
                "q": q, "e": torch.from_numpy(data["e"]).float()}

    fusion_train, fusion_held = fusion_inputs(train), fusion_inputs(held_objects)
    fusion_held_grippers = fusion_inputs(held_grippers)  # episodes with unseen gripper morphologies
    metrics["fusion"], artifacts, fusion_traces = {}, {}, {}
    for variant, inject in (("latent_env", True), ("latent", False)):
        # Without e in its input the latent-only model could only guess e from shape and gripper; weighting that
        # guess (lambda_E) just spends the shared decoder on noise (q error 3.9 vs 1.0 degrees), so it is off there.
        fusion = FusionAutoencoder(FusionConfig(d_T=d_T, d_G=config.gripper_latent, d_e=fusion_train["e"].shape[1],
                                                inject_env=inject,
                                                lambda_q=config.lambda_q, lambda_E=config.lambda_E if inject else 0.0))
        fm = _train_fusion(run, f"fusion_{variant}", fusion, fusion_train, fusion_held, config)
        fusion_traces[variant] = fm["I_nce"]
        metrics["fusion"][variant] = {k: v for k, v in fm.items() if k != "I_nce"}
        # Scored on every call, not kept in the stage checkpoint, so a fit finished before it existed gains it.
        metrics["fusion"][variant]["held_out_grippers"] = _reconstruction_errors(fusion, fusion_held_grippers)
        encoder = GrammarEncoder(target, gripper, fusion, grid=config.data.grid, fill=config.data.fill)
        path = out / "artifacts" / variant
        encoder.save(path, overwrite=True)  # always from this fit's final checkpoints, so never stale
        artifacts[variant] = str(path.relative_to(out))
        metrics["fusion"][variant]["artifact_hash"] = GrammarEncoder.load(path).content_hash
    metrics["artifacts"] = artifacts
    metrics["wall_s_this_run"] = time.perf_counter() - started
    _figures(out, targets, held_objects, sides["held"], config)
    _infonce_figure(out, {variant: fusion_traces[variant] for variant in fusion_traces}, metrics["fusion"], config)
    write_json(out / "metrics.json", metrics, indent=2)
    run.writer.close()
    return metrics


def _figures(out: Path, targets: dict, held: dict, held_sides, config: FitConfig) -> None:
    """Loss curves, and held-out reconstructions at every latent size (the paper's 'Target encoding' figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for name, (_, losses) in targets.items():
        ax.plot(np.convolve(losses, np.ones(20) / 20, mode="valid"), label=name)
    ax.set_xlabel("step")
    ax.set_ylabel("reconstruction loss (20-step mean)")
    ax.set_yscale("log")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(figures / "losses.png", dpi=120)
    plt.close(fig)

    picks = list(range(min(3, len(held["full"]))))
    latents = [d for d in config.target_latents]
    fig = plt.figure(figsize=(2.2 * (len(latents) + 2), 2.2 * len(picks)))
    for row, i in enumerate(picks):
        panels = [("input (perceived)", held["perceived"][i]), ("full shape", held["full"][i])]
        for d in latents:
            model = targets[f"target_perceived_{d}"][0]
            with torch.no_grad():
                x = torch.from_numpy(held["perceived"][i:i + 1].astype(np.float32))[:, None]
                logits, _ = model.decode(model.encode(x, torch.from_numpy(held_sides[i:i + 1])))
            panels.append((f"{d}-D", model.occupancy(logits)[0, 0].numpy()))
        for col, (title, grid) in enumerate(panels):
            ax = fig.add_subplot(len(picks), len(panels), row * len(panels) + col + 1, projection="3d")
            _draw_voxels(ax, grid)
            ax.set_axis_off()
            ax.set_title(f"{title}\n{held['object_id'][i]}" if col == 0 else title, fontsize=7)
    fig.tight_layout()
    fig.savefig(figures / "target_encoding.png", dpi=110)
    plt.close(fig)


def exposed_faces(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The faces of occupied voxels that border empty space (or the grid's edge): corners (F, 4, 3) in voxel units
    and outward normals (F, 3). What matplotlib's `voxels()` draws, without its one collection per voxel."""
    grid = np.asarray(grid, bool)
    if grid.ndim != 3:
        raise ValueError(f"grid must be 3-D, got shape {grid.shape}")
    padded = np.pad(grid, 1)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]])
    corners, normals = [], []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for side in (-1, 1):
            neighbour = np.roll(padded, -side, axis=axis)[1:-1, 1:-1, 1:-1]  # the voxel at index + side
            cells = np.argwhere(grid & ~neighbour)
            offsets = np.zeros((4, 3))
            offsets[:, axis] = side > 0
            offsets[:, others] = square
            corners.append(cells[:, None, :] + offsets[None])
            normal = np.zeros(3)
            normal[axis] = side
            normals.append(np.repeat(normal[None], len(cells), axis=0))
    return np.concatenate(corners), np.concatenate(normals)


def _draw_voxels(ax, grid: np.ndarray, color=(0.85, 0.38, 0.23)) -> None:
    """Occupied voxels as one shaded polygon collection (matplotlib's voxels() builds one collection per voxel:
    ~70 s for the 12 panels of an undertrained 32^3 fit; this: well under a second)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    corners, normals = exposed_faces(grid)
    light = np.array([-0.4, -0.6, 0.7]) / np.linalg.norm([-0.4, -0.6, 0.7])
    shade = 0.45 + 0.55 * np.clip(normals @ light, 0.0, 1.0)
    if len(corners):
        ax.add_collection3d(Poly3DCollection(corners, facecolors=shade[:, None] * np.asarray(color),
                                             edgecolors="none"))
    n = np.asarray(grid).shape
    ax.set_xlim(0, n[0])
    ax.set_ylim(0, n[1])
    ax.set_zlim(0, n[2])
    ax.set_box_aspect(n)


def _infonce_figure(out: Path, traces: dict, fusion_metrics: dict, config: FitConfig) -> None:
    """I_NCE during fusion training (the training critic's estimate, which the hinge acts on) against the ceiling
    I_max, and the honest held-out estimate before and after training (a fresh critic, held-out codes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bars) = plt.subplots(1, 2, figsize=(9, 3.2), gridspec_kw={"width_ratios": [2, 1]})
    for i, (variant, trace) in enumerate(traces.items()):
        trace = np.asarray(trace)
        k = min(50, len(trace))
        ax.plot(np.convolve(trace, np.ones(k) / k, mode="valid"), color=f"C{i}", label=variant)
    ax.axhline(config.mi_i_max, color="0.3", ls="--", lw=1, label=f"I_max = {config.mi_i_max}")
    ax.set_xlabel("fusion step")
    ax.set_ylabel("I_NCE, training critic (nats)")
    ax.legend(fontsize=7)
    names = list(fusion_metrics)
    x = np.arange(len(names))
    before = [fusion_metrics[n]["I_nce_held_out_before"] for n in names]
    after = [fusion_metrics[n]["I_nce_held_out_after"] for n in names]
    bars.bar(x - 0.18, before, 0.36, label="before training")
    bars.bar(x + 0.18, after, 0.36, label="after (hinge on)")
    bars.axhline(0, color="0.5", lw=0.8)
    bars.set_xticks(x, names, fontsize=8)
    bars.set_ylabel("held-out I_NCE (nats)")
    bars.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "figures" / "infonce.png", dpi=120)
    plt.close(fig)
