"""Networks built from a world's spaces: an encoder exposing its feature vector `h`, and Q / policy heads with
one output per action of the world's `Discrete(n)`.

- a flat `Box` (GridNav's `egocentric` observations, MiniGrid's flattened image): `MLPEncoder`;
- an image-like `Box` (C, H, W) or (H, W, C): `ImageEncoder`, a small CNN;
- GridNav's `grid` observations (the world's encoder hint "recentred-planes"): `GridEncoder` re-centres the four
  planes on the agent (a (2H-1) x (2W-1) window, outside the grid reading as obstacle, so the agent is always in
  the middle and the goal plane says where the goal lies relative to it), then a small CNN. The re-centring is
  what lets one network generalise over random maps: the policy becomes translation-invariant.

The widths are the config's `hidden` (DQN's and BC's): one ReLU layer per entry for the MLP; the CNNs' one linear
layer after their convolutions has the last width. The gate of the RIL module reads `h` (the last width) from
both the RL and the IL network.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces as gym_spaces
from torch import nn

from rilnav.worlds import World

Q_HIDDEN = (128, 128)
"""DQN's default widths (`DQNConfig.hidden`), chosen by measurement (docs/algorithms.md, "Network width")."""
POLICY_HIDDEN = (256, 256)
"""Behaviour cloning's default widths (`BCConfig.hidden`): narrower learned as well from 2,000 demonstrations but
slower from few, and not on every seed with grid observations (docs/algorithms.md, "Network width")."""
LEGACY_HIDDEN = (256, 256)
"""The widths of every network made before the width was a config field: a run directory that records none."""
DEFAULT_HIDDEN = Q_HIDDEN


def check_hidden(owner: object, name: str = "hidden", empty: bool = False) -> tuple[int, ...]:
    """`owner.<name>` as a tuple of widths, or a `ValueError` naming the field: a non-empty list of integers in
    1..65536 (`empty`: the empty list too)."""
    value = getattr(owner, name)
    widths = tuple(value) if isinstance(value, (list, tuple)) else None
    if widths is None or (not widths and not empty) or \
            any(isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= 65536 for w in widths):
        what = "a list" if empty else "a non-empty list"
        raise ValueError(f"{name}={value!r} must be {what} of layer widths, integers in 1..65536")
    object.__setattr__(owner, name, widths)
    return widths


class GridEncoder(nn.Module):
    """(B, 4, H, W) uint8 planes -> (B, hidden) features."""

    def __init__(self, height: int, width: int, channels: int = 32, hidden: int = Q_HIDDEN[-1]) -> None:
        super().__init__()
        self.height, self.width = height, width
        self.conv = nn.Sequential(
            nn.Conv2d(3, channels // 2, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(channels // 2, channels, 3, stride=2, padding=1), nn.ReLU(),
        )
        with torch.no_grad():
            conv_features = self.conv(torch.zeros(1, 3, 2 * height - 1, 2 * width - 1)).numel()
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(conv_features, hidden), nn.ReLU())
        self.out_features = hidden

    def recentre(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, 4, H, W) -> (B, 3, 2H-1, 2W-1): obstacles (outside = 1), agents, goal, agent at the centre."""
        batch, _, height, width = obs.shape
        planes = obs[:, :3].float()
        padded = nn.functional.pad(planes, (width - 1, width - 1, height - 1, height - 1))
        padded[:, 0] = nn.functional.pad(planes[:, 0], (width - 1, width - 1, height - 1, height - 1), value=1.0)
        where = obs[:, 3].reshape(batch, -1).argmax(dim=1)
        rows, cols = where // width, where % width
        row_index = rows[:, None] + torch.arange(2 * height - 1, device=obs.device)[None, :]
        col_index = cols[:, None] + torch.arange(2 * width - 1, device=obs.device)[None, :]
        batch_index = torch.arange(batch, device=obs.device)[:, None, None]
        window = padded.permute(0, 2, 3, 1)[batch_index, row_index[:, :, None], col_index[:, None, :]]
        return window.permute(0, 3, 1, 2)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(self.recentre(obs)))


def input_scale(space: gym_spaces.Box) -> np.ndarray:
    """Per feature of a flat Box, the factor that brings it within [-1, 1]: 1 / the largest magnitude of its
    bounds where that is finite and above 1 (a position in metres, a count), else 1 (GridNav's and MiniGrid's
    observations are in [-1, 1] already; an unbounded feature is left as it is)."""
    low, high = (np.abs(np.asarray(bound, dtype=np.float64)).reshape(-1) for bound in (space.low, space.high))
    bound = np.maximum(low, high)
    return np.where(np.isfinite(bound) & (bound > 1), 1.0 / np.where(np.isfinite(bound), bound, 1.0), 1.0
                    ).astype(np.float32)


class MLPEncoder(nn.Module):
    """(B, D) -> (B, hidden[-1]) features: each input feature scaled into [-1, 1] from its space's bounds
    (`input_scale`), then one ReLU layer per width."""

    def __init__(self, in_features: int, hidden: tuple[int, ...] = DEFAULT_HIDDEN,
                 scale: np.ndarray | None = None) -> None:
        super().__init__()
        scale = np.ones(in_features, dtype=np.float32) if scale is None else np.asarray(scale, dtype=np.float32)
        self.scaled = bool((scale != 1).any())
        self.register_buffer("input_scale", torch.as_tensor(scale), persistent=False)  # (from the world: not saved)
        layers: list[nn.Module] = []
        for width in hidden:
            layers += [nn.Linear(in_features, width), nn.ReLU()]
            in_features = width
        self.net = nn.Sequential(*layers)
        self.out_features = hidden[-1]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        obs = obs.float()
        return self.net(obs * self.input_scale if self.scaled else obs)


class ImageEncoder(nn.Module):
    """(B, C, H, W) or (B, H, W, C) images (uint8 scaled by 1/255) -> (B, hidden): two convolutions, a layer."""

    def __init__(self, shape: tuple[int, int, int], channels_last: bool, scale: float,
                 hidden: int = Q_HIDDEN[-1]) -> None:
        super().__init__()
        self.channels_last, self.scale = channels_last, scale
        in_channels = shape[-1] if channels_last else shape[0]
        self.conv = nn.Sequential(nn.Conv2d(in_channels, 16, 3, padding=1), nn.ReLU(),
                                  nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(), nn.Flatten())
        with torch.no_grad():
            probe = torch.zeros(1, *shape)
            conv_features = self.conv(self._planes(probe)).shape[1]
        self.fc = nn.Sequential(nn.Linear(conv_features, hidden), nn.ReLU())
        self.out_features = hidden

    def _planes(self, obs: torch.Tensor) -> torch.Tensor:
        planes = obs.float() * self.scale
        return planes.permute(0, 3, 1, 2) if self.channels_last else planes

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(self._planes(obs)))


def make_encoder(world: World, hidden: tuple[int, ...] = DEFAULT_HIDDEN) -> nn.Module:
    """The encoder for the world's observations (see the module docstring)."""
    if world.encoder == "recentred-planes":
        config = world.config
        return GridEncoder(config.height, config.width, hidden=hidden[-1])
    shape = world.observation_shape
    if len(shape) == 1:
        return MLPEncoder(shape[0], hidden, input_scale(world.observation_space))
    if len(shape) == 3:
        channels_last = shape[-1] < shape[0]
        scale = 1 / 255 if world.observation_dtype == np.uint8 else 1.0
        return ImageEncoder(shape, channels_last, scale, hidden=hidden[-1])
    raise ValueError(f"observations of shape {shape} are neither flat nor images: rilnav's networks take a flat "
                     "Box or an image-like (C, H, W) / (H, W, C) Box")


class EncoderWithHead(nn.Module):
    """The world's encoder and a linear head with one output per action; `features(obs)` is `h`."""

    default_hidden: tuple[int, ...] = DEFAULT_HIDDEN

    def __init__(self, world: World, hidden: tuple[int, ...] | None = None) -> None:
        super().__init__()
        self.hidden = tuple(hidden) if hidden is not None else self.default_hidden
        self.encoder = make_encoder(world, self.hidden)
        self.head = nn.Linear(self.encoder.out_features, world.n_actions)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encoder(obs)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs))


class QNetwork(EncoderWithHead):
    """The RL network: outputs Q(s, .) for each action; its features are `h_rl`."""

    default_hidden = Q_HIDDEN


class PolicyNetwork(EncoderWithHead):
    """The IL network: outputs action logits; its features are `h_il`."""

    default_hidden = POLICY_HIDDEN
