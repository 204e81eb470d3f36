"""The visual variant's pieces: a small CNN over the one-shot RGB-D snapshot (v_0), a replay buffer that keeps
one snapshot per episode instead of one per transition, and the SAC that trains the CNN through the critic loss.

Memory: a transition of the visual variant is ~30 bytes of vectors plus a 16 KB image; storing the image per
transition (twice, obs and next obs) would take ~16 GB at 500k transitions. The snapshot is constant within an
episode, so the buffer stores it once per episode and each transition keeps the episode's slot number.

Compute: SB3's SAC with separate actor and critic extractors runs the CNN five times per update (actor on obs and
next obs, critic on obs twice, target critic on next obs) and back-propagates three of them. `SnapshotSAC` runs
one CNN (shared by actor and critic, trained by the critic loss only, as the paper's v_0 and as in SAC-AE / DrQ)
once with its gradient and the target CNN once: the snapshot of a transition's next observation is its
observation's snapshot, and the actor sees the CNN's output detached. `adaptgrasp bench sac` measures both.

Augmentation (TrainConfig.visual.image_shift, on by default): DrQ's random shift (Kostrikov et al. 2020), each sampled snapshot
shifted by up to +-k pixels, independently for the online CNN and the target CNN; evaluation and acting see the
snapshot as rendered.

Episode-grouped batches (TrainConfig.visual.snapshot_group = k, 4 by default): the batch holds B/k episodes with k transitions
each, so both CNNs run on B/k snapshots instead of B. Each transition still has probability 1/N of being any one of
the N stored (an episode is picked in proportion to its stored transitions, then k of them uniformly, with
replacement); what changes is that a batch's transitions are no longer independent draws.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN, MultiInputPolicy
from torch import nn

from adaptgrasp.learning.split_entropy import (
    HeldFlags,
    SplitEntropySAC,
    squashed_sample,
)


class SnapshotCNN(BaseFeaturesExtractor):
    """v_0 = CNN(image) (d_v features) concatenated with p_t. SB3 scales the uint8 image space to [0, 1] first."""

    def __init__(self, observation_space: spaces.Dict, features_dim: int = 32, channels_last: bool = True):
        image = observation_space["image"]
        channels, size = image.shape[0], image.shape[1]
        super().__init__(observation_space, features_dim + observation_space["p"].shape[0])
        self.cnn = nn.Sequential(
            nn.Conv2d(channels, 16, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            flat = self.cnn(torch.zeros(1, channels, size, size)).shape[1]
        self.head = nn.Sequential(nn.Linear(flat, features_dim), nn.LayerNorm(features_dim), nn.Tanh())
        # channels_last: the images go in as NHWC, which oneDNN convolves faster (the shifted update 19 % less time
        # on 1 torch thread, 13 % on 2, `adaptgrasp bench sac`); the weights stay contiguous, as the checkpoints and
        # the fused Adam's moments hold them (a moment laid out unlike its weight would be applied to the wrong entries)
        self.memory_format = torch.channels_last if channels_last else torch.contiguous_format

    def encode(self, image: torch.Tensor) -> torch.Tensor:
        """v_0 of a batch of images (already scaled to [0, 1]); the same features in either memory format."""
        return self.head(self.cnn(image.float().contiguous(memory_format=self.memory_format)))

    @staticmethod
    def join(v: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
        return torch.cat([v, p.float()], dim=1)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.join(self.encode(observations["image"]), observations["p"])


def random_shift(images: torch.Tensor, pad: int) -> torch.Tensor:
    """Each image of a (B, C, H, W) batch padded by `pad` pixels (edges replicated) and cropped back to H x W at a
    random offset: a shift by up to +-pad pixels, its own per image (DrQ's augmentation). Done as one gather with
    clamped pixel indices, which is the same crop: ~8 ms for 256 RGB-D 64 x 64 float images on one core (beside a
    training run), against ~40 ms for padding and indexing the crops and ~16 ms for a Python loop of slices."""
    if pad == 0:
        return images
    batch, channels, height, width = images.shape
    dy, dx = (torch.randint(-pad, pad + 1, (batch, 1), device=images.device) for _ in range(2))
    rows = (torch.arange(height, device=images.device) + dy).clamp_(0, height - 1)
    cols = (torch.arange(width, device=images.device) + dx).clamp_(0, width - 1)
    pixels = (rows[:, :, None] * width + cols[:, None, :]).view(batch, 1, height * width)
    flat = images.reshape(batch, channels, height * width)
    return flat.gather(2, pixels.expand(batch, channels, height * width)).view(batch, channels, height, width)


class SnapshotReplayBuffer(DictReplayBuffer):
    """A DictReplayBuffer for {"image", ...} observations whose image is constant within an episode.

    Each transition stores its episode's slot in an image table; a slot is freed once no transition refers to it,
    and the table grows (doubling) when every slot is taken, so no image a stored transition needs is overwritten."""

    def __init__(self, buffer_size: int, observation_space: spaces.Dict, action_space: spaces.Space,
                 device="auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True, initial_slots: int | None = None):
        if "image" not in observation_space.spaces:
            raise ValueError("SnapshotReplayBuffer needs an observation space with an 'image' entry")
        vectors = spaces.Dict({k: v for k, v in observation_space.spaces.items() if k != "image"})
        super().__init__(buffer_size, vectors, action_space, device, n_envs=n_envs,
                         optimize_memory_usage=optimize_memory_usage,
                         handle_timeout_termination=handle_timeout_termination)
        self.image_space = observation_space["image"]
        # SB3 splits buffer_size over the environments: self.buffer_size rows of n_envs transitions each
        slots = initial_slots or max(4 * n_envs, self.buffer_size * n_envs // 40)
        self.images = np.zeros((slots, *self.image_space.shape), dtype=self.image_space.dtype)
        self.references = np.zeros(slots, dtype=np.int64)
        self.slot_of = np.full((self.buffer_size, n_envs), -1, dtype=np.int64)
        # an episode's transitions fill consecutive rows of its env's column and leave oldest first, so its stored
        # ones are the references[slot] rows from oldest_row[slot] on (what grouped sampling draws from)
        self.oldest_row = np.zeros(slots, dtype=np.int64)
        self.column = np.zeros(slots, dtype=np.int64)
        self._current = np.full(n_envs, -1, dtype=np.int64)  # the slot of each env's running episode
        self._free = list(range(slots - 1, -1, -1))

    def __setstate__(self, state) -> None:
        self.__dict__.update(state)
        if "oldest_row" not in state:  # saved before grouped sampling: recover the rows from slot_of
            self._index_episodes()

    def _index_episodes(self) -> None:
        self.oldest_row = np.zeros(len(self.images), dtype=np.int64)
        self.column = np.zeros(len(self.images), dtype=np.int64)
        rows = np.roll(np.arange(self.buffer_size), -self.pos) if self.full else np.arange(self.pos)  # oldest first
        for env in range(self.n_envs):
            slots = self.slot_of[rows, env]
            stored, first = np.unique(slots, return_index=True)
            keep = stored >= 0
            self.oldest_row[stored[keep]], self.column[stored[keep]] = rows[first[keep]], env

    def _allocate(self) -> int:
        if not self._free:
            old = len(self.images)
            self.images = np.concatenate([self.images, np.zeros_like(self.images)])
            self.references, self.oldest_row, self.column = (
                np.concatenate([a, np.zeros_like(a)]) for a in (self.references, self.oldest_row, self.column))
            self._free = list(range(2 * old - 1, old - 1, -1))
        return self._free.pop()

    def _release(self, slot: int) -> None:
        self.references[slot] -= 1
        self.oldest_row[slot] = (self.oldest_row[slot] + 1) % self.buffer_size
        if self.references[slot] == 0 and slot not in self._current:
            self._free.append(int(slot))

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        for env in range(self.n_envs):
            if self._current[env] < 0 or not np.array_equal(self.images[self._current[env]], obs["image"][env]):
                previous = self._current[env]
                self._current[env] = slot = self._allocate()
                self.images[slot] = obs["image"][env]
                self.oldest_row[slot], self.column[slot] = self.pos, env
                if previous >= 0 and self.references[previous] == 0:
                    self._free.append(int(previous))
            old = self.slot_of[self.pos, env]
            self.slot_of[self.pos, env] = self._current[env]
            self.references[self._current[env]] += 1
            if old >= 0:
                self._release(old)
        vectors = lambda o: {k: v for k, v in o.items() if k != "image"}  # noqa: E731
        super().add(vectors(obs), vectors(next_obs), action, reward, done, infos)

    @property
    def stored_images(self) -> int:
        return int((self.references > 0).sum())

    def sample_episodes(self, episodes: int, per_episode: int, env=None):
        """A batch of `episodes` x `per_episode` transitions, each episode's consecutive, whose observations' "image"
        holds one snapshot per episode (`episodes` of them, in the batch's order). An episode is drawn with
        probability proportional to its stored transitions (through a uniform transition of the buffer, as
        `sample` draws), then its transitions uniformly with replacement: every transition's chance to fill a
        given place of the batch is 1/N, as in `sample`."""
        if episodes < 1 or per_episode < 1:
            raise ValueError(f"sample_episodes needs episodes >= 1 and per_episode >= 1, got {episodes}, {per_episode}")
        upper = self.buffer_size if self.full else self.pos
        slots = self.slot_of[np.random.randint(0, upper, size=episodes), np.random.randint(0, self.n_envs, episodes)]
        offsets = (np.random.random((episodes, per_episode)) * self.references[slots, None]).astype(np.int64)
        rows = ((self.oldest_row[slots, None] + offsets) % self.buffer_size).ravel()
        columns = np.repeat(self.column[slots], per_episode)
        samples = self._gather(rows, columns, self.to_torch(self.images[slots]))
        return self._attach(samples, rows, columns)

    def _attach(self, samples, batch_inds: np.ndarray, env_indices: np.ndarray):
        """What a mixin adds to grouped samples (`HeldFlags`: the held flags); here nothing."""
        return samples

    def _get_samples(self, batch_inds: np.ndarray, env=None) -> DictReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        return self._gather(batch_inds, env_indices, self.to_torch(self.images[self.slot_of[batch_inds, env_indices]]))

    def _gather(self, batch_inds: np.ndarray, env_indices: np.ndarray, images: torch.Tensor) -> DictReplayBufferSamples:
        def gather(store):
            out = {key: self.to_torch(value[batch_inds, env_indices, :]) for key, value in store.items()}
            out["image"] = images  # the next observation of a transition belongs to the same episode
            return out

        return DictReplayBufferSamples(
            observations=gather(self.observations),
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations=gather(self.next_observations),
            dones=self.to_torch(self.dones[batch_inds, env_indices]
                                * (1 - self.timeouts[batch_inds, env_indices])).reshape(-1, 1),
            rewards=self.to_torch(self.rewards[batch_inds, env_indices].reshape(-1, 1)),
        )


class HeldDictSamples(NamedTuple):
    """SB3's DictReplayBufferSamples plus whether each transition's state and next state hold the object (0/1)."""

    observations: dict[str, torch.Tensor]
    actions: torch.Tensor
    next_observations: dict[str, torch.Tensor]
    dones: torch.Tensor
    rewards: torch.Tensor
    discounts: torch.Tensor | None
    held: torch.Tensor
    next_held: torch.Tensor


class HeldSnapshotReplayBuffer(HeldFlags, SnapshotReplayBuffer):
    """SnapshotReplayBuffer with the held flags of `learning.split_entropy.HeldFlags` (TrainConfig.held_target_entropy
    on the visual variant)."""

    samples_class = HeldDictSamples


class SnapshotSACPolicy(MultiInputPolicy):
    """SAC's policy with one snapshot CNN shared by actor and critic, optimized with the critic (SB3's sharing
    optimizes it with the actor); the target critic keeps its own, Polyak-averaged copy."""

    def __init__(self, *args, **kwargs):
        kwargs["share_features_extractor"] = True
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        encoder = {id(p) for p in self.actor.features_extractor.parameters()}
        self.actor.optimizer = self.optimizer_class([p for p in self.actor.parameters() if id(p) not in encoder],
                                                    lr=lr_schedule(1), **self.optimizer_kwargs)
        self.critic.optimizer = self.optimizer_class(self.critic.parameters(), lr=lr_schedule(1),
                                                     **self.optimizer_kwargs)


class SnapshotSAC(SplitEntropySAC):
    """The project's SAC update (`learning.split_entropy.SplitEntropySAC.train`) with the snapshot CNN run once with
    its gradient (critic loss) and the target CNN once per update: the actor, and the actor loss's Q, read the CNN
    output of this update's critic step, detached. image_shift > 0: random_shift on the sampled snapshots, drawn
    independently for the online and the target CNN. snapshot_group k > 1: batches of B/k episodes x k transitions
    (`SnapshotReplayBuffer.sample_episodes`), each CNN run on the B/k snapshots and its features repeated k times."""

    def __init__(self, *args, image_shift: int = 0, snapshot_group: int = 1, **kwargs):
        self.image_shift = image_shift  # saved with the model, so a restored run goes on augmenting alike
        self.snapshot_group = snapshot_group  # saved too: a restored run goes on sampling alike
        if snapshot_group < 1 or kwargs.get("batch_size", 256) % snapshot_group:
            raise ValueError(f"snapshot_group must be >= 1 and divide batch_size, got {snapshot_group}")
        held = kwargs.get("held_target_entropy") is not None
        kwargs.setdefault("replay_buffer_class", HeldSnapshotReplayBuffer if held else SnapshotReplayBuffer)
        super().__init__(*args, **kwargs)

    def _scaled(self, images: torch.Tensor) -> torch.Tensor:
        """Sampled snapshots as the CNN takes them: SB3's preprocess_obs (float() / 255) with the division in place,
        the same values with one 16 MB batch and one pass fewer. The shift comes before this, on the uint8 snapshots:
        the same pixels, with a quarter of the bytes to gather."""
        images = images.float()
        return images.div_(255.0) if self.policy.normalize_images else images

    def _per_transition(self, v: torch.Tensor) -> torch.Tensor:
        return v if self.snapshot_group == 1 else v.repeat_interleave(self.snapshot_group, dim=0)

    def _sample(self, batch_size: int):
        if self.snapshot_group == 1:
            return self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
        return self.replay_buffer.sample_episodes(batch_size // self.snapshot_group, self.snapshot_group,
                                                  env=self._vec_normalize_env)

    def _inputs(self, data) -> tuple:
        encoder = self.critic.features_extractor
        image = data.observations["image"]  # also the next observation's image: one snapshot per episode
        self._online_image = self._scaled(random_shift(image, self.image_shift))
        v = self._per_transition(encoder.encode(self._online_image))
        v_fixed = v.detach()
        p, next_p = data.observations["p"], data.next_observations["p"]
        return encoder.join(v_fixed, p), encoder.join(v_fixed, next_p), encoder.join(v, p)

    def _target_inputs(self, data, inputs: tuple):
        target_encoder = self.critic_target.features_extractor
        # unshifted, both CNNs read the one scaled batch; shifted, the target draws its own shift
        image = self._scaled(random_shift(data.observations["image"], self.image_shift)) if self.image_shift \
            else self._online_image
        return target_encoder.join(self._per_transition(target_encoder.encode(image)), data.next_observations["p"])

    def _pi(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(action, log-probability per dimension) of the actor's squashed Gaussian on given features."""
        latent = self.actor.latent_pi(features)
        log_std = torch.clamp(self.actor.log_std(latent), LOG_STD_MIN, LOG_STD_MAX)
        return squashed_sample(self.actor, self.actor.mu(latent), log_std)

    def _q(self, critic, features: torch.Tensor, actions: torch.Tensor) -> list[torch.Tensor]:
        x = torch.cat([features, actions], dim=1)
        return [q(x) for q in critic.q_networks]
