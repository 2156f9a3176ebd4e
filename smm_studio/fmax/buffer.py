"""A fixed-size ring replay buffer of torch tensors (no per-sample Python on add or sample).

Transitions arrive one vector-env step at a time, a row per env, so an env's next transition is `stride` (the
number of envs) rows on; `last` marks the transitions that end an episode, and `sample_n_step` follows both to
an n-step return's rows.
"""

from __future__ import annotations

import torch


class ReplayBuffer:
    FIELDS = ("obs", "action", "next_obs", "next_features", "last")

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, feature_dim: int):
        self.capacity = capacity
        self.data = {
            "obs": torch.zeros(capacity, obs_dim),
            "action": torch.zeros(capacity, act_dim),
            "next_obs": torch.zeros(capacity, obs_dim),
            "next_features": torch.zeros(capacity, feature_dim),
            "last": torch.zeros(capacity, dtype=torch.bool),  # next_obs is its episode's last observation
        }
        self.stride: int | None = None  # rows per add: the same every time, or n-step returns are refused
        self.pos = 0
        self.size = 0

    def add(self, **batch: torch.Tensor) -> None:
        """Add a batch of transitions, each field [n, dim] (`last` [n], False when not given)."""
        n = len(batch["obs"])
        batch.setdefault("last", torch.zeros(n, dtype=torch.bool))
        self.stride = n if self.stride in (None, n) else 0
        if self.pos + n <= self.capacity:  # the usual case: one contiguous slice copy per field, no index tensor
            for key in self.FIELDS:
                self.data[key][self.pos:self.pos + n] = batch[key]
        else:
            idx = (self.pos + torch.arange(n)) % self.capacity
            for key in self.FIELDS:
                self.data[key][idx] = batch[key]
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def end_episodes(self) -> None:
        """Mark the newest row of every env as its episode's last (the envs were reset mid-episode)."""
        if self.size and self.stride:
            self.data["last"][(self.pos - 1 - torch.arange(self.stride)) % self.capacity] = True

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        idx = torch.randint(0, self.size, (batch_size,), generator=generator)
        return {key: value[idx] for key, value in self.data.items()}

    def sample_n_step(self, batch_size: int, steps: int, gamma: float) -> dict[str, torch.Tensor]:
        """`batch_size` random transitions with what an n-step return needs: `rows` [batch, steps], the buffer rows of
        each one's next `steps` transitions (the first its own), `weights` [batch, steps], gamma^j for the rows the
        return sums and 0 past its episode's end or past the newest transition, `discount` [batch], gamma^k for the k
        rows summed, and `next_obs` of the k-th row (to bootstrap from). A reward per row gives the return as
        (rewards[rows] * weights).sum(1)."""
        if not self.stride:
            raise ValueError("n-step returns need adds of one fixed size (a row per env)")
        first = torch.randint(0, self.size, (batch_size,))
        # A row's age: how many rows were added after it. Row j of a return is j strides younger.
        offsets = torch.arange(steps) * self.stride
        age = (self.pos - 1 - first) % self.capacity
        rows = (first[:, None] + offsets) % self.capacity
        written = offsets <= age[:, None]
        # Row j counts while rows 0..j-1 did not end the episode (`last` of a row not yet written is stale: masked).
        ends = (self.data["last"][rows] & written).int()
        valid = written & (torch.cumsum(ends, 1) - ends == 0)
        k = valid.sum(1)
        weights = valid * gamma ** torch.arange(steps, dtype=torch.float32)
        final = rows.gather(1, (k - 1)[:, None]).squeeze(1)
        return {"obs": self.data["obs"][first], "action": self.data["action"][first], "rows": rows,
                "weights": weights, "discount": gamma ** k.float(), "next_obs": self.data["next_obs"][final]}

    def sample_features(self, batch_size: int) -> torch.Tensor:
        """The next_features of `batch_size` random transitions (the discriminator's negatives)."""
        return self.data["next_features"][torch.randint(0, self.size, (batch_size,))]

    def sample_recent_features(self, batch_size: int, recent: int) -> torch.Tensor:
        """The next_features of `batch_size` transitions drawn from the newest `recent` only (near on-policy)."""
        recent = min(recent, self.size)
        return self.data["next_features"][(self.pos - 1 - torch.randint(0, recent, (batch_size,))) % self.capacity]

    def state_dict(self) -> dict:
        return {"data": {k: v[: self.size].clone() for k, v in self.data.items()}, "pos": self.pos, "size": self.size,
                "stride": self.stride}

    def load_state_dict(self, state: dict) -> None:
        size = state["size"]
        if size > self.capacity:
            raise ValueError(f"checkpoint buffer holds {size} transitions; capacity is {self.capacity}")
        for k in self.FIELDS:
            if k == "last" and k not in state["data"]:  # a checkpoint from before n-step returns: no row continues
                self.data[k][:size] = True
                continue
            self.data[k][:size] = state["data"][k]
        self.pos, self.size = state["pos"], size
        self.stride = state.get("stride")
