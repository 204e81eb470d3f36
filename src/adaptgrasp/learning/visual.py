"""The visual variant's pieces: a small CNN over the one-shot RGB-D snapshot (v_0), and a replay buffer that keeps
one snapshot per episode instead of one per transition.

Memory: a transition of the visual variant is ~30 bytes of vectors plus a 16 KB image; storing the image per
transition (twice, obs and next obs) would take ~16 GB at 500k transitions. The snapshot is constant within an
episode, so the buffer stores it once per episode and each transition keeps the episode's slot number.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from torch import nn


class SnapshotCNN(BaseFeaturesExtractor):
    """v_0 = CNN(image) (d_v features) concatenated with p_t. SB3 scales the uint8 image space to [0, 1] first."""

    def __init__(self, observation_space: spaces.Dict, features_dim: int = 32):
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

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([self.head(self.cnn(observations["image"].float())), observations["p"].float()], dim=1)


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
        self._current = np.full(n_envs, -1, dtype=np.int64)  # the slot of each env's running episode
        self._free = list(range(slots - 1, -1, -1))

    def _allocate(self) -> int:
        if not self._free:
            old = len(self.images)
            self.images = np.concatenate([self.images, np.zeros_like(self.images)])
            self.references = np.concatenate([self.references, np.zeros_like(self.references)])
            self._free = list(range(2 * old - 1, old - 1, -1))
        return self._free.pop()

    def _release(self, slot: int) -> None:
        self.references[slot] -= 1
        if self.references[slot] == 0 and slot not in self._current:
            self._free.append(int(slot))

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        for env in range(self.n_envs):
            if self._current[env] < 0 or not np.array_equal(self.images[self._current[env]], obs["image"][env]):
                previous = self._current[env]
                self._current[env] = slot = self._allocate()
                self.images[slot] = obs["image"][env]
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

    def _get_samples(self, batch_inds: np.ndarray, env=None) -> DictReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        images = self.to_torch(self.images[self.slot_of[batch_inds, env_indices]])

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
