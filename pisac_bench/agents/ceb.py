"""The CEB heads of PI-SAC and the generative variant's decoder.

- :class:`CEBHead`: MLP 128-128 ReLU on ``[feature, conditioning]`` -> a 50-d mean (last layer at a
  tiny initial scale) -> BatchNorm (epsilon 1e-3) with batch statistics always; the distribution
  Gaussian around the mean. The forward encoder ``e(z|x)`` conditions on the flattened actions
  ``a_t..a_{t+2}``, the backward encoder ``b(z|y)`` on the rewards ``r_t..r_{t+2}``.
- :class:`Decoder`: the generative ablation's decoders of ``y0`` and ``r0`` from ``z``, as the released
  code builds them (``utils.SimpleDeconv`` and ``utils.MLP`` in train_pisac.py's generative branch).
"""

from __future__ import annotations

import math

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
#: Running-statistics rate of a representation head's BatchNorm: the Keras default (momentum 0.99,
#: PyTorch's convention 1 - 0.99).
BATCH_NORM_MOMENTUM = 0.01


class CEBHead(nn.Module):
    """``[feature (B, F), conditioning (B, K)] -> mean (B, Z)``; ``K`` may be 0.

    ``forward`` normalizes with the batch's statistics (the CEB objective's training mode). With
    ``running_stats=True`` (a Representation PI-SAC head) each ``forward`` also updates running
    statistics, and :meth:`representation` is the mean ``z_e^det`` normalized by them: a function of
    one observation, usable when acting.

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
        running_stats: bool = False,
    ) -> None:
        super().__init__()
        self.conditioning_dim = conditioning_dim
        self.net = mlp(feature_dim + conditioning_dim, hidden, z_dim)
        last: nn.Linear = self.net[-1]  # type: ignore[assignment]
        with torch.no_grad():
            last.weight.mul_(LAST_LAYER_INIT_SCALE)
        self.norm = nn.BatchNorm1d(
            z_dim, eps=BATCH_NORM_EPS, momentum=BATCH_NORM_MOMENTUM, track_running_stats=running_stats
        )

    def _pre_norm(self, features: torch.Tensor, conditioning: torch.Tensor | None) -> torch.Tensor:
        if self.conditioning_dim:
            if conditioning is None or conditioning.shape[-1] != self.conditioning_dim:
                raise ValueError(f"expected conditioning of size {self.conditioning_dim}")
            features = torch.cat([features, conditioning.to(features.dtype)], dim=-1)
        return self.net(features).float()

    def forward(self, features: torch.Tensor, conditioning: torch.Tensor | None) -> torch.Tensor:
        """The mean of the unit-variance Gaussian, ``(B, Z)``, float32 (batch statistics)."""
        return self.norm(self._pre_norm(features, conditioning))

    def representation(self, features: torch.Tensor) -> torch.Tensor:
        """``z_e^det`` ``(B, Z)`` float32 of features ``(B, F)``.

        The mean, normalized by the running statistics (any ``B``, 1 included); the head must take
        no conditioning.
        """
        norm = self.norm
        if norm.running_mean is None or norm.running_var is None or self.conditioning_dim:
            raise ValueError(
                "only a head built with running_stats=True and no conditioning has a representation"
            )
        return nn.functional.batch_norm(
            self._pre_norm(features, None),
            norm.running_mean,
            norm.running_var,
            norm.weight,
            norm.bias,
            training=False,
            eps=norm.eps,
        )


def _doubling_deconv(in_channels: int, out_channels: int) -> nn.ConvTranspose2d:
    """Kernel 3, stride 2, 'same' padding: doubles the height and width."""
    return nn.ConvTranspose2d(in_channels, out_channels, 3, stride=2, padding=1, output_padding=1)


class Decoder(nn.Module):
    """``z (B, Z) -> pixels (B, C, S, S)`` in (0, 1) and rewards ``(B, R)``: the released decoders.

    Pixels (the released ``SimpleDeconv``): Dense ``Z -> P*P`` (no activation) reshaped to one
    ``P x P`` channel, ``P = max(ceil(sqrt(Z)), ceil(S ** (1/8)))`` (8 for Z = 50, S = 84); transposed
    convolutions of 128, 64, 32 and C filters, kernels 3, 3, 11, 3, strides 2, 2, 1, 2 ('same',
    'same', 'valid', 'same': 8 -> 16 -> 32 -> 42 -> 84), ReLU after the first two only; a sigmoid.
    Rewards (the released ``MLP`` with hidden dims ``(Z, Z // 2, R)``): Dense Z, ReLU, Dense Z // 2,
    Dense R (the released MLP activates all but its last two layers).

    Example:
        >>> pixels, rewards = Decoder(z_dim=50, out_channels=9, reward_dim=3)(torch.zeros(2, 50))
        >>> tuple(pixels.shape), tuple(rewards.shape)
        ((2, 9, 84, 84), (2, 3))
    """

    def __init__(self, z_dim: int, out_channels: int, reward_dim: int, image_size: int = 84) -> None:
        super().__init__()
        self.proj_size = max(math.ceil(math.sqrt(z_dim)), math.ceil(image_size ** (1 / 8)))
        side = (4 * self.proj_size + 10) * 2
        if side != image_size:
            raise ValueError(
                f"the released decoder maps a {self.proj_size}x{self.proj_size} projection to "
                f"{side}x{side} pixels, not {image_size}x{image_size}"
            )
        self.proj = nn.Linear(z_dim, self.proj_size**2)
        self.deconvs = nn.Sequential(
            _doubling_deconv(1, 128),
            nn.ReLU(),
            _doubling_deconv(128, 64),
            nn.ReLU(),
            nn.ConvTranspose2d(64, 32, 11, stride=1),
            _doubling_deconv(32, out_channels),
        )
        self.reward = nn.Sequential(
            nn.Linear(z_dim, z_dim),
            nn.ReLU(),
            nn.Linear(z_dim, z_dim // 2),
            nn.Linear(z_dim // 2, reward_dim),
        )
        glorot_init_(self)

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicted pixels ``(B, C, S, S)`` in (0, 1) and rewards ``(B, R)``, float32."""
        h = self.proj(z).view(z.shape[0], 1, self.proj_size, self.proj_size)
        return torch.sigmoid(self.deconvs(h).float()), self.reward(z).float()
