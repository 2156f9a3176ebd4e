"""A fixed-size ring replay buffer of torch tensors (no per-sample Python on add or sample)."""

from __future__ import annotations

import torch


class ReplayBuffer:
    FIELDS = ("obs", "action", "next_obs", "next_features")

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, feature_dim: int):
        self.capacity = capacity
        self.data = {
            "obs": torch.zeros(capacity, obs_dim),
            "action": torch.zeros(capacity, act_dim),
            "next_obs": torch.zeros(capacity, obs_dim),
            "next_features": torch.zeros(capacity, feature_dim),
        }
        self.pos = 0
        self.size = 0

    def add(self, **batch: torch.Tensor) -> None:
        """Add a batch of transitions, each field [n, dim]."""
        n = len(batch["obs"])
        if self.pos + n <= self.capacity:  # the usual case: one contiguous slice copy per field, no index tensor
            for key in self.FIELDS:
                self.data[key][self.pos:self.pos + n] = batch[key]
        else:
            idx = (self.pos + torch.arange(n)) % self.capacity
            for key in self.FIELDS:
                self.data[key][idx] = batch[key]
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        idx = torch.randint(0, self.size, (batch_size,), generator=generator)
        return {key: value[idx] for key, value in self.data.items()}

    def sample_features(self, batch_size: int) -> torch.Tensor:
        """The next_features of `batch_size` random transitions (the discriminator's negatives)."""
        return self.data["next_features"][torch.randint(0, self.size, (batch_size,))]

    def sample_recent_features(self, batch_size: int, recent: int) -> torch.Tensor:
        """The next_features of `batch_size` transitions drawn from the newest `recent` only (near on-policy)."""
        recent = min(recent, self.size)
        return self.data["next_features"][(self.pos - 1 - torch.randint(0, recent, (batch_size,))) % self.capacity]

    def state_dict(self) -> dict:
        return {"data": {k: v[: self.size].clone() for k, v in self.data.items()}, "pos": self.pos, "size": self.size}

    def load_state_dict(self, state: dict) -> None:
        size = state["size"]
        if size > self.capacity:
            raise ValueError(f"checkpoint buffer holds {size} transitions; capacity is {self.capacity}")
        for k in self.FIELDS:
            self.data[k][:size] = state["data"][k]
        self.pos, self.size = state["pos"], size
