"""The benchmark's demo: scripted success rates (nominal, randomized, hard corner), a video and a snapshot sheet."""

from __future__ import annotations

import os
import time
from pathlib import Path

from adaptgrasp.files import write_json
from adaptgrasp.sim.episodes import run_episode, summarize
from adaptgrasp.sim.scripted import (
    Oracle,
    ScriptedController,
    ScriptedSettings,
    run_episodes,
)
from adaptgrasp.sim.task import GraspLiftEnv

HARD_CORNER = {"mu_obj": 0.2, "mu_gripper": 0.6, "mass_scale": 1.6, "gravity_z": -11.0}
"""Slippery, heavy, high gravity: the regime where lift speed must depend on e."""

CONTROLLERS = {
    "fixed_fast": ("fixed", ScriptedSettings(lift_speed=1.0)),
    "fixed_slow": ("fixed", ScriptedSettings(lift_speed=0.3)),
    "adaptive": ("adaptive", ScriptedSettings()),
}


def new_run_dir(root: str | os.PathLike) -> Path:
    """A fresh folder under root named by the time, so earlier results are never overwritten."""
    root = Path(root)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for suffix in [""] + [f"-{i}" for i in range(1, 100)]:
        path = root / f"{stamp}{suffix}"
        try:
            path.mkdir(parents=True, exist_ok=False)
            return path
        except FileExistsError:
            continue
    raise RuntimeError(f"could not create a new run folder under {root}")


def scripted_table(episodes: int, seed: int, progress: bool = True) -> dict:
    """Success of every controller in three regimes, same episode seeds for all (a paired comparison)."""
    regimes = {
        "nominal": (GraspLiftEnv(snapshot=False, randomize_physics=False), None),
        "randomized": (GraspLiftEnv(snapshot=False), None),
        "hard_corner": (GraspLiftEnv(snapshot=False), {"physics": HARD_CORNER}),
    }
    table = {}
    for regime, (env, options) in regimes.items():
        table[regime] = {}
        for name, (mode, settings) in CONTROLLERS.items():
            records = run_episodes(env, ScriptedController(mode, settings), episodes, seed, options, progress)
            table[regime][name] = summarize(records)
        env.close()
    return table


def record_video(path: Path, episodes: int, seed: int, fps: int = 20) -> None:
    """Render a few adaptive-controller episodes from the view camera into an MP4 (and a GIF beside it)."""
    import imageio.v2 as imageio

    env = GraspLiftEnv(snapshot=False, render_mode="rgb_array")
    frames = []

    class Filmed(Oracle):  # the frame after each reset, then one per step (on_step)
        def start(self, env, obs=None, info=None):
            frames.append(env.render())
            super().start(env)

    oracle = Filmed(ScriptedController("adaptive"))
    for i in range(episodes):
        run_episode(env, oracle, seed + i, on_step=lambda *_: frames.append(env.render()))
        frames.extend([frames[-1]] * (fps // 2))  # hold the last frame half a second
    env.close()
    imageio.mimsave(path.with_suffix(".mp4"), frames, fps=fps, macro_block_size=8)
    imageio.mimsave(path.with_suffix(".gif"), frames[::2], duration=2000 / fps, loop=0)


def contact_sheet(path: Path, episodes: int, seed: int) -> None:
    """PNG grid: the one-shot RGB, depth and target mask of several episodes, titled with what was drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = GraspLiftEnv()
    fig, axes = plt.subplots(episodes, 3, figsize=(7.5, 2.5 * episodes), squeeze=False)
    for row in range(episodes):
        _, info = env.reset(seed=seed + row)
        snap = info["snapshot"]
        phys = info["physics"]
        title = (f"{info['object_id']}  gripper {info['gripper_id']}\n"
                 f"mu_obj {phys['mu_obj']:.2f}  mass x{phys['mass_scale']:.2f}  g {phys['gravity_z']:.1f}")
        axes[row, 0].imshow(snap["rgb"])
        axes[row, 0].set_title(title, fontsize=7, loc="left")
        depth = axes[row, 1].imshow(snap["depth"], cmap="viridis", vmin=0.3, vmax=0.9)
        fig.colorbar(depth, ax=axes[row, 1], fraction=0.046, label="depth (m)")
        axes[row, 2].imshow(snap["segmentation"], cmap="gray")
        axes[row, 2].set_title(f"target pixels: {int(snap['segmentation'].sum())}", fontsize=7)
        for ax in axes[row]:
            ax.set_xticks([])
            ax.set_yticks([])
    env.close()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_demo(out_root: str, episodes: int, video_episodes: int, sheet_episodes: int, seed: int) -> dict:
    if episodes < 1 or video_episodes < 0 or sheet_episodes < 0:
        raise ValueError("episodes must be >= 1; video_episodes and sheet_episodes >= 0")
    out = new_run_dir(out_root)
    table = scripted_table(episodes, seed)
    result = {"episodes_per_cell": episodes, "seed": seed, "success": table, "hard_corner_physics": HARD_CORNER}
    write_json(out / "scripted.json", result, indent=2)
    if video_episodes:
        record_video(out / "episodes", video_episodes, seed)
    if sheet_episodes:
        contact_sheet(out / "snapshots.png", sheet_episodes, seed)
    result["out"] = str(out)
    return result


def format_table(table: dict) -> str:
    names = list(CONTROLLERS)
    lines = [f"{'regime':<12} " + " ".join(f"{n:>11}" for n in names)]
    for regime, row in table.items():
        lines.append(f"{regime:<12} " + " ".join(f"{row[n]['success_rate']:>11.3f}" for n in names))
    return "\n".join(lines)
