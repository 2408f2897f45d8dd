"""Networks: an encoder per observation mode exposing its feature vector `h`, and Q / policy heads.

- `GridEncoder` (`grid` observations): re-centres the four planes on the agent (a (2H-1) x (2W-1) window,
  outside the grid reading as obstacle, so the agent is always in the middle and the goal plane says where
  the goal lies relative to it), then a small CNN. The re-centring is what lets one network generalise over
  random maps: the policy becomes translation-invariant.
- `EgocentricEncoder` (`egocentric` observations): an MLP.

The gate of the RIL module reads `h` from both the RL and the IL network.
"""

from __future__ import annotations

import torch
from torch import nn

from rilnav.env.config import GridNavConfig
from rilnav.env.core import observation_shape

HIDDEN = 256
N_ACTIONS = 4


class GridEncoder(nn.Module):
    """(B, 4, H, W) uint8 planes -> (B, HIDDEN) features."""

    def __init__(self, height: int, width: int, channels: int = 32, hidden: int = HIDDEN) -> None:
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


class EgocentricEncoder(nn.Module):
    """(B, 3 V^2 + 2) float32 -> (B, HIDDEN) features."""

    def __init__(self, in_features: int, hidden: int = HIDDEN) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_features, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        self.out_features = hidden

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs.float())


def make_encoder(config: GridNavConfig) -> nn.Module:
    """The encoder for the config's observation mode."""
    if config.obs_mode == "grid":
        return GridEncoder(config.height, config.width)
    return EgocentricEncoder(observation_shape(config)[0])


class EncoderWithHead(nn.Module):
    """The observation mode's encoder and a linear head to four outputs; `features(obs)` is `h`."""

    def __init__(self, config: GridNavConfig) -> None:
        super().__init__()
        self.encoder = make_encoder(config)
        self.head = nn.Linear(self.encoder.out_features, N_ACTIONS)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        return self.encoder(obs)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs))


class QNetwork(EncoderWithHead):
    """The RL network: outputs Q(s, .) for the four actions; its features are `h_rl`."""


class PolicyNetwork(EncoderWithHead):
    """The IL network: outputs action logits; its features are `h_il`."""
