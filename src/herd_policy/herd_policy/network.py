"""The Q-network: the Nature-DQN trunk (Mnih et al. 2015), as the paper uses it.

conv 32 8x8 stride 4 -> ReLU -> conv 64 4x4 stride 2 -> ReLU -> conv 64 3x3 stride 1 -> ReLU
-> flatten -> FC 512 -> ReLU -> FC n_actions. Input: uint8 frame stacks ``(B, 4, 84, 84)``,
scaled to [0, 1] inside :meth:`QNetwork.forward`. Output: Q-values ``(B, n_actions)`` float32.

The constructor arguments are recorded in :attr:`QNetwork.config` so a checkpoint can rebuild
the network without the trainer: ``QNetwork.from_config(ckpt["network"])``.

:class:`QEnsemble` makes several such networks (snapshots of one run) act as one by averaging
their Q-values.
"""

from __future__ import annotations

import torch
from torch import nn


class QNetwork(nn.Module):
    """Nature-DQN Q-network.

    Args:
        n_actions: number of discrete actions (8).
        in_channels: frames per observation stack (4).
        frame_size: side of the square input frame in px (84).
        hidden: width of the fully connected layer (512).
    """

    def __init__(self, n_actions: int = 8, in_channels: int = 4, frame_size: int = 84, hidden: int = 512):
        super().__init__()
        for name, value, low in (("n_actions", n_actions, 1), ("in_channels", in_channels, 1),
                                 ("frame_size", frame_size, 36), ("hidden", hidden, 1)):
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"QNetwork {name} must be an integer >= {low}, got {value!r}")
        self._config = {"n_actions": n_actions, "in_channels": in_channels,
                        "frame_size": frame_size, "hidden": hidden}
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, 32, kernel_size=8, stride=4), nn.ReLU(),
            nn.Conv2d(32, 64, kernel_size=4, stride=2), nn.ReLU(),
            nn.Conv2d(64, 64, kernel_size=3, stride=1), nn.ReLU(),
            nn.Flatten(),
        )
        side = ((frame_size - 8) // 4 + 1 - 4) // 2 + 1 - 2  # 84 -> 20 -> 9 -> 7
        self.head = nn.Sequential(nn.Linear(64 * side * side, hidden), nn.ReLU(), nn.Linear(hidden, n_actions))

    @property
    def config(self) -> dict:
        """The constructor keyword arguments (a copy)."""
        return dict(self._config)

    @classmethod
    def from_config(cls, config: dict) -> "QNetwork":
        """Rebuild from :attr:`config`; unknown keys raise ``ValueError``."""
        allowed = {"n_actions", "in_channels", "frame_size", "hidden"}
        unknown = set(config) - allowed
        if unknown:
            raise ValueError(f"unknown QNetwork config key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")
        return cls(**config)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs (B, C, S, S)`` uint8 (or float already in [0, 1]) -> Q-values ``(B, n_actions)``."""
        x = obs.float() / 255.0 if obs.dtype == torch.uint8 else obs
        return self.head(self.features(x))


class QEnsemble(nn.Module):
    """Q-networks of one architecture acting as one: the mean of their Q-values.

    This is Averaged-DQN's estimate (Anschel et al. 2017) used at acting time: DQN's greedy
    policy swings between nearby snapshots of one run, and their average is steadier than any
    one of them. Same call signature and output as :class:`QNetwork`.
    """

    def __init__(self, members: list[QNetwork]):
        super().__init__()
        members = list(members)
        if not members:
            raise ValueError("QEnsemble needs at least one member network")
        for i, m in enumerate(members):
            if not isinstance(m, QNetwork):
                raise ValueError(f"QEnsemble member {i} is a {type(m).__name__}, not a QNetwork")
            if m.config != members[0].config:
                raise ValueError(f"QEnsemble member {i} has network {m.config}, member 0 has {members[0].config}")
        self.members = nn.ModuleList(members)

    @property
    def config(self) -> dict:
        """The members' (common) QNetwork config."""
        return self.members[0].config

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.float() / 255.0 if obs.dtype == torch.uint8 else obs
        return torch.stack([m(x) for m in self.members]).mean(dim=0)
