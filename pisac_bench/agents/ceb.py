"""The CEB heads of PI-SAC and the generative variant's decoder.

- :class:`CEBHead`: MLP 128-128 ReLU on ``[feature, conditioning]`` -> a 50-d mean (last layer at a
  tiny initial scale) -> BatchNorm (epsilon 1e-3) with batch statistics always; the distribution
  Gaussian around the mean. The forward encoder ``e(z|x)`` conditions on the flattened actions
  ``a_t..a_{t+2}``, the backward encoder ``b(z|y)`` on the rewards ``r_t..r_{t+2}``.
- :class:`Decoder`: the generative ablation's ``d(y, r | z)``, transposed convolutions mirroring the
  encoder (35 -> 37 -> 39 -> 41 -> 84) and a reward MLP.
"""

from __future__ import annotations

import torch
from torch import nn

from pisac_bench.agents.networks import glorot_init_, mlp

__all__ = ["CEBHead", "Decoder"]

#: Scale of the heads' last-layer Glorot-uniform init ("tiny" in the released code; 0.01 here).
LAST_LAYER_INIT_SCALE = 0.01
#: Epsilon of the heads' BatchNorm: the Keras default the released encoders.py uses (PyTorch's
#: default is 1e-5). It matters: the untrained heads' outputs vary across a batch by about 6e-6, so
#: 1e-5 would scale each z-mean dimension to std ~0.6 where the released code gives ~0.08.
BATCH_NORM_EPS = 1e-3


class CEBHead(nn.Module):
    """``[feature (B, F), conditioning (B, K)] -> mean (B, Z)``; ``K`` may be 0.

    Example:
        >>> head = CEBHead(feature_dim=50, conditioning_dim=3)
        >>> head(torch.randn(8, 50), torch.randn(8, 3)).shape
        torch.Size([8, 50])
    """

    def __init__(
        self,
        feature_dim: int,
        conditioning_dim: int,
        z_dim: int = 50,
        hidden: tuple[int, ...] = (128, 128),
    ) -> None:
        super().__init__()
        self.conditioning_dim = conditioning_dim
        self.net = mlp(feature_dim + conditioning_dim, hidden, z_dim)
        last: nn.Linear = self.net[-1]  # type: ignore[assignment]
        with torch.no_grad():
            last.weight.mul_(LAST_LAYER_INIT_SCALE)
        self.norm = nn.BatchNorm1d(z_dim, eps=BATCH_NORM_EPS, track_running_stats=False)

    def forward(self, features: torch.Tensor, conditioning: torch.Tensor | None) -> torch.Tensor:
        """The mean of the unit-variance Gaussian, ``(B, Z)``, float32."""
        if self.conditioning_dim:
            if conditioning is None or conditioning.shape[-1] != self.conditioning_dim:
                raise ValueError(f"expected conditioning of size {self.conditioning_dim}")
            features = torch.cat([features, conditioning.to(features.dtype)], dim=-1)
        return self.norm(self.net(features).float())


class Decoder(nn.Module):
    """``z (B, Z) -> pixels (B, C, 84, 84)`` in [0, 1] units and rewards ``(B, R)``."""

    def __init__(self, z_dim: int, out_channels: int, reward_dim: int, channels: int = 32) -> None:
        super().__init__()
        self.channels = channels
        self.linear = nn.Linear(z_dim, channels * 35 * 35)
        self.deconvs = nn.Sequential(
            nn.ReLU(),
            nn.ConvTranspose2d(channels, channels, 3, stride=1),  # 37
            nn.ReLU(),
            nn.ConvTranspose2d(channels, channels, 3, stride=1),  # 39
            nn.ReLU(),
            nn.ConvTranspose2d(channels, channels, 3, stride=1),  # 41
            nn.ReLU(),
            nn.ConvTranspose2d(channels, out_channels, 3, stride=2, output_padding=1),  # 84
        )
        self.reward = mlp(z_dim, (128,), reward_dim)
        glorot_init_(self)

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicted mean pixels ``(B, C, 84, 84)`` and rewards ``(B, R)``, float32."""
        h = self.linear(z).view(z.shape[0], self.channels, 35, 35)
        return self.deconvs(h).float(), self.reward(z).float()
