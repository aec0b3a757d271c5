"""The Q-network: the Nature-DQN trunk (Mnih et al. 2015), as the paper uses it, or a small one.

``trunk="nature"`` (the default, the paper's): conv 32 8x8 stride 4 -> ReLU -> conv 64 4x4
stride 2 -> ReLU -> conv 64 3x3 stride 1 -> ReLU -> flatten -> FC 512 -> ReLU -> FC n_actions.
``trunk="small"`` (issue 22, arm 3: a cheaper learner): the frame averaged 2 x 2 (84 -> 42 px)
-> conv 16 4x4 stride 2 -> ReLU -> conv 32 3x3 stride 2 -> ReLU -> conv 32 3x3 stride 1 -> ReLU
-> flatten -> FC ``hidden`` -> ReLU -> FC n_actions: ~1.6 M multiply-adds per frame stack
against the Nature trunk's ~9.3 M. Input: uint8 frame stacks ``(B, 4, 84, 84)``, scaled to
[0, 1] inside :meth:`QNetwork.forward`. Output: Q-values ``(B, n_actions)`` float32.

The constructor arguments are recorded in :attr:`QNetwork.config` so a checkpoint can rebuild
the network without the trainer: ``QNetwork.from_config(ckpt["network"])``.

:class:`QEnsemble` makes several such networks (snapshots of one run) act as one by averaging
their Q-values; without autograd it runs the members as one batched network (the same
Q-values, bit for bit, as the members one after another: see :meth:`QEnsemble.forward`).
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import torch
import torch.nn.functional as F
from torch import nn


class QNetwork(nn.Module):
    """Nature-DQN Q-network.

    Args:
        n_actions: number of discrete actions (8).
        in_channels: frames per observation stack (4).
        frame_size: side of the square input frame in px (84).
        hidden: width of the fully connected layer (512).
        trunk: ``nature`` or ``small`` (module docstring).
    """

    TRUNKS = ("nature", "small")

    def __init__(self, n_actions: int = 8, in_channels: int = 4, frame_size: int = 84, hidden: int = 512,
                 trunk: str = "nature"):
        super().__init__()
        for name, value, low in (("n_actions", n_actions, 1), ("in_channels", in_channels, 1),
                                 ("frame_size", frame_size, 36), ("hidden", hidden, 1)):
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"QNetwork {name} must be an integer >= {low}, got {value!r}")
        if trunk not in self.TRUNKS:
            raise ValueError(f"QNetwork trunk must be one of {self.TRUNKS}, got {trunk!r}")
        self._config = {"n_actions": n_actions, "in_channels": in_channels,
                        "frame_size": frame_size, "hidden": hidden}
        if trunk == "nature":
            self.features = nn.Sequential(
                nn.Conv2d(in_channels, 32, kernel_size=8, stride=4), nn.ReLU(),
                nn.Conv2d(32, 64, kernel_size=4, stride=2), nn.ReLU(),
                nn.Conv2d(64, 64, kernel_size=3, stride=1), nn.ReLU(),
                nn.Flatten(),
            )
            side, width = ((frame_size - 8) // 4 + 1 - 4) // 2 + 1 - 2, 64  # 84 -> 20 -> 9 -> 7
        else:
            self._config["trunk"] = trunk  # only where it is not the default: older model files stay as they were
            self.features = nn.Sequential(
                nn.AvgPool2d(2),
                nn.Conv2d(in_channels, 16, kernel_size=4, stride=2), nn.ReLU(),
                nn.Conv2d(16, 32, kernel_size=3, stride=2), nn.ReLU(),
                nn.Conv2d(32, 32, kernel_size=3, stride=1), nn.ReLU(),
                nn.Flatten(),
            )
            side, width = ((frame_size // 2 - 4) // 2 + 1 - 3) // 2 + 1 - 2, 32  # 84 -> 42 -> 20 -> 9 -> 7
        if side < 1:
            raise ValueError(f"QNetwork frame_size {frame_size} is too small for the {trunk} trunk")
        self.head = nn.Sequential(nn.Linear(width * side * side, hidden), nn.ReLU(), nn.Linear(hidden, n_actions))

    @property
    def trunk(self) -> str:
        return self._config.get("trunk", "nature")

    @property
    def config(self) -> dict:
        """The constructor keyword arguments (a copy)."""
        return dict(self._config)

    @classmethod
    def from_config(cls, config: dict) -> "QNetwork":
        """Rebuild from :attr:`config`; unknown keys raise ``ValueError``."""
        allowed = {"n_actions", "in_channels", "frame_size", "hidden", "trunk"}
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

    ``workers`` (attribute, default 1): threads the members' own layers are spread over when
    autograd is off (see :meth:`forward`); each member still runs on one thread with the same
    operations, so the Q-values do not depend on it.
    """

    def __init__(self, members: list[QNetwork], workers: int = 1):
        super().__init__()
        self.workers = int(workers)
        members = list(members)
        if not members:
            raise ValueError("QEnsemble needs at least one member network")
        for i, m in enumerate(members):
            if not isinstance(m, QNetwork):
                raise ValueError(f"QEnsemble member {i} is a {type(m).__name__}, not a QNetwork")
            if m.config != members[0].config:
                raise ValueError(f"QEnsemble member {i} has network {m.config}, member 0 has {members[0].config}")
        self.members = nn.ModuleList(members)
        self._layers = [layer for m in self.members for layer in m.modules() if isinstance(layer, (nn.Conv2d, nn.Linear))]
        self._stacked: tuple | None = None  # (key of the members' weights, the batched weights)

    @property
    def config(self) -> dict:
        """The members' (common) QNetwork config."""
        return self.members[0].config

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The mean of the members' Q-values.

        With autograd off (``torch.inference_mode`` / ``no_grad``, as when acting) the members run
        as one network: conv 1 as one convolution with every member's filters, conv 2 as one
        grouped convolution (a group per member), conv 3 and the fully connected layers per member
        on the same operands as :meth:`forward_members` (convs 3 in one grouped call and the
        linear layers as one batched matmul would round differently). Its Q-values equal
        :meth:`forward_members`' bit for bit (test_network.py checks it on the shipped model's
        frames); at batch 1 it costs ~0.7x of the members one after another. With ``workers`` > 1
        the members after conv 2 are shared out over that many threads (the calling one and
        ``workers - 1`` of a pool; each thread runs its members with one torch thread): at
        batch 1 the members' weights (~32 MB for five, read once per call) are then read by
        two cores at once.
        With autograd on it is :meth:`forward_members` (gradients reach the members).
        """
        x = obs.float() / 255.0 if obs.dtype == torch.uint8 else obs
        if torch.is_grad_enabled() and any(p.requires_grad for p in self.parameters()):
            return self.forward_members(x)
        if self.members[0].trunk != "nature":  # the batched layout is the Nature trunk's
            return self.forward_members(x)
        return self._forward_batched(x)

    def forward_members(self, obs: torch.Tensor) -> torch.Tensor:
        """The reference: each member's Q-values on its own, then their mean."""
        x = obs.float() / 255.0 if obs.dtype == torch.uint8 else obs
        return torch.stack([m(x) for m in self.members]).mean(dim=0)

    def _weights_key(self) -> tuple:
        # A weight changed in place (load_state_dict, an optimizer step) bumps its version; a
        # move (``.to``) or a new Parameter changes its storage: either rebuilds the batched
        # weights. (The layers themselves are the members' at construction.)
        tensors = [t for layer in self._layers for t in (layer.weight, layer.bias)]
        try:
            return tuple((t.data_ptr(), t._version) for t in tensors)
        except RuntimeError:  # inference tensors keep no version counter
            return tuple(t.data_ptr() for t in tensors)

    def _batched_weights(self) -> dict:
        key = self._weights_key()
        if self._stacked is None or self._stacked[0] != key:
            convs = [[layer for layer in m.features if isinstance(layer, nn.Conv2d)] for m in self.members]
            first, second = [c[0] for c in convs], [c[1] for c in convs]
            linears = [[layer for layer in m.head if isinstance(layer, nn.Linear)] for m in self.members]
            w = {
                "conv1": (torch.cat([c.weight for c in first]).detach(), torch.cat([c.bias for c in first]).detach(),
                          first[0].stride),
                "conv2": (torch.cat([c.weight for c in second]).detach(), torch.cat([c.bias for c in second]).detach(),
                          second[0].stride),
                "conv3": [(c[2].weight.detach(), c[2].bias.detach(), c[2].stride) for c in convs],
                "fc": [[(lin.weight.detach(), lin.bias.detach()) for lin in member] for member in linears],
                "split": second[0].out_channels,
            }
            self._stacked = (key, w)
        return self._stacked[1]

    def _forward_batched(self, x: torch.Tensor) -> torch.Tensor:
        w = self._batched_weights()
        h = F.conv2d(x, w["conv1"][0], w["conv1"][1], stride=w["conv1"][2]).relu_()
        h = F.conv2d(h, w["conv2"][0], w["conv2"][1], stride=w["conv2"][2], groups=len(self.members)).relu_()
        jobs = list(zip(h.split(w["split"], dim=1), w["conv3"], w["fc"]))
        workers = max(1, min(self.workers, len(jobs)))
        if workers == 1:
            return torch.stack(_member_tails(jobs)).mean(dim=0)
        # Contiguous shares, the calling thread's first: the outputs stay in member order.
        bounds = [len(jobs) * k // workers for k in range(workers + 1)]
        shares = [jobs[bounds[k]:bounds[k + 1]] for k in range(workers)]
        inference = torch.is_inference_mode_enabled()
        futures = [_pool(workers - 1).submit(_member_tails, share, inference) for share in shares[1:]]
        out = _member_tails(shares[0])
        for f in futures:
            out += f.result()
        return torch.stack(out).mean(dim=0)


def _member_tails(jobs: list, inference: bool | None = None) -> list[torch.Tensor]:
    """Conv 3 and the linear layers of some members: ``jobs`` of (conv 2 output part, conv 3
    weights, linear weights). ``inference`` (on a pool thread: the caller's mode; grad is off)."""
    if inference is not None:
        with torch.inference_mode() if inference else torch.no_grad():
            return _member_tails(jobs)
    out = []
    for part, (cw, cb, stride), fc in jobs:
        z = F.conv2d(part, cw, cb, stride=stride).relu_().flatten(1)
        for i, (lw, lb) in enumerate(fc):
            z = F.linear(z, lw, lb)
            if i + 1 < len(fc):
                z = z.relu_()
        out.append(z)
    return out


_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def _pool(threads: int) -> ThreadPoolExecutor:
    """The process's pool for ensemble members (grown to ``threads`` threads when asked for more);
    its threads run torch with one thread each."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None or _POOL._max_workers < threads:
            _POOL = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="qensemble",
                                       initializer=torch.set_num_threads, initargs=(1,))
        return _POOL
