"""Trajectory replay buffer for off-policy episodic RL (TOP-ERL: the buffer B of Algorithm 4).

Whole episodes of T steps are stored in a preallocated FIFO ring and sampled with replacement. Per episode:

* `contexts` (F,): what the policy saw at the reset (its input s_0);
* `states` (T, S): s_0..s_{T-1}, observation plus time (s); V(s_T) is 0 (fixed-length episodes, no bootstrap);
* `init_pos`, `init_vel` (T, D): the boundary state of a segment starting at step t (init_time t dt): row 0
  the measured start state, row t > 0 the commanded (desired) state at t dt;
* `actions` (T, 2D): the sampled ProDMP's desired (position, velocity) at (t + 1) dt, the critic's "action";
* `rewards` (T,), `dones` (T,) (1 at the last step).

The buffer's `state_dict` holds the filled part, so a checkpoint restores it exactly (exact resume).
"""

from __future__ import annotations

import torch
from torch import Tensor

from mpil.rl.rollout import EpisodeBatch, episode_rewards

FIELDS = ("contexts", "states", "init_pos", "init_vel", "actions", "rewards", "dones")


class ReplayBuffer:
    """A FIFO ring of `capacity` episodes of `steps` steps (tensors of `dtype` on `device`)."""

    def __init__(self, capacity: int, steps: int, *, context_dim: int, state_dim: int, num_dof: int,
                 dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu") -> None:
        if capacity < 1:
            raise ValueError(f"top_erl.buffer_size must be >= 1, got {capacity}")
        self.capacity, self.steps, self.num_dof = int(capacity), int(steps), int(num_dof)
        shapes = {"contexts": (context_dim,), "states": (steps, state_dim), "init_pos": (steps, num_dof),
                  "init_vel": (steps, num_dof), "actions": (steps, 2 * num_dof), "rewards": (steps,),
                  "dones": (steps,)}
        self.data = {k: torch.zeros(self.capacity, *shape, dtype=dtype, device=device) for k, shape in shapes.items()}
        self.size = 0  # episodes held
        self.next = 0  # slot of the next episode

    def __len__(self) -> int:
        return self.size

    def add(self, batch: EpisodeBatch, reward_event: str = "") -> None:
        """Store the episodes of `batch` (oldest overwritten first), their rewards moved onto the step of
        `reward_event` where one is named (train.reward_event, `episode_rewards`)."""
        some = self.data["states"]
        b = batch.tensors(some.dtype, some.device)
        b["rewards"] = episode_rewards(batch, b["rewards"], reward_event)
        n, t = b["rewards"].shape
        if t != self.steps:
            raise ValueError(f"episodes of {t} steps do not fit a buffer of {self.steps}-step episodes")
        init_pos = torch.cat([b["init_pos"][:, None], b["desired_pos"][:, :-1]], 1)
        init_vel = torch.cat([b["init_vel"][:, None], b["desired_vel"][:, :-1]], 1)
        dones = torch.zeros(n, t, dtype=some.dtype, device=some.device)
        dones[:, -1] = 1.0
        new = {"contexts": b["contexts"], "states": b["states"][:, :-1], "init_pos": init_pos, "init_vel": init_vel,
               "actions": torch.cat([b["desired_pos"], b["desired_vel"]], -1), "rewards": b["rewards"],
               "dones": dones}
        n = min(n, self.capacity)  # a batch larger than the ring keeps its last episodes
        slots = (self.next + torch.arange(n, device=some.device)) % self.capacity
        for key, value in new.items():
            self.data[key][slots] = value[-n:]
        self.next = (self.next + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, count: int, generator: torch.Generator) -> dict[str, Tensor]:
        """`count` episodes drawn uniformly with replacement: each field (count, ...)."""
        if self.size == 0:
            raise ValueError("the replay buffer is empty")
        idx = torch.randint(0, self.size, (count,), generator=generator).to(self.data["states"].device)
        return {k: v[idx] for k, v in self.data.items()}

    def state_dict(self) -> dict:
        return {"size": self.size, "next": self.next, **{k: v[:self.size].clone() for k, v in self.data.items()}}

    def load_state_dict(self, state: dict) -> None:
        missing = [k for k in FIELDS if k not in state]
        if missing:
            raise ValueError(f"the checkpoint's replay buffer lacks {', '.join(missing)} (saved by another version "
                             f"of mpil? it holds {', '.join(sorted(state))})")
        self.size, self.next = int(state["size"]), int(state["next"])
        for key in FIELDS:
            self.data[key][:self.size] = state[key].to(self.data[key])
