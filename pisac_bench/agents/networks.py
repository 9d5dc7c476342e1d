"""Networks of the reference agents, as the PI-SAC paper's appendix and released code build them.

- :class:`ConvEncoder`: 4 conv layers 3x3, 32 channels, strides 2,1,1,1, no padding
  (84 -> 41 -> 39 -> 37 -> 35), each followed by FRN + TLU; flatten (39200) -> linear 50 -> LayerNorm.
- :class:`Actor`: MLP 256-256 ReLU -> mean and std of a tanh-squashed Gaussian, std = exp(raw).
- :class:`TwinCritic`: two MLPs 256-256 ReLU on [feature, action].
- Glorot-uniform weights and zero biases everywhere, the critic's last layer included.
"""

from __future__ import annotations

import math
from typing import TypeVar

import torch
from torch import nn

from pisac_bench.agents.frn import FRN, compiled_fn

__all__ = [
    "Actor",
    "ConvEncoder",
    "TwinCritic",
    "glorot_init_",
    "mlp",
    "squashed_gaussian_log_prob",
    "unit_pixels",
]


M = TypeVar("M", bound=nn.Module)


def glorot_init_(module: M) -> M:
    """Glorot-uniform weights and zero biases for every Linear and Conv2d in ``module``."""
    for m in module.modules():
        if isinstance(m, (nn.Linear, nn.Conv2d, nn.ConvTranspose2d)):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    return module


def unit_pixels(pixels: torch.Tensor, dtype: torch.dtype, channels_last: bool) -> torch.Tensor:
    """``(B, C, H, W)`` in [0, 255] -> ``pixels / 255`` in float32, then cast to ``dtype``.

    ``dtype`` is the one the first conv computes in (bfloat16 under bf16 autocast), so the conv does
    not cast its input again; the result is channels_last when ``channels_last``.
    """
    x = (pixels.float() / 255.0).to(dtype)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    return x


class ConvEncoder(nn.Module):
    """Pixels ``(B, 3 * stack, 84, 84)`` uint8 -> features ``(B, 50)``.

    Pixels are divided by 255. Example:
        >>> enc = ConvEncoder(in_channels=9)
        >>> enc(torch.zeros(2, 9, 84, 84, dtype=torch.uint8)).shape
        torch.Size([2, 50])
        >>> enc.conv_output_shape((84, 84))
        (32, 35, 35)
    """

    def __init__(
        self,
        in_channels: int = 9,
        image_size: int = 84,
        channels: int = 32,
        feature_dim: int = 50,
        strides: tuple[int, ...] = (2, 1, 1, 1),
        compiled: bool = False,
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = in_channels
        for stride in strides:
            conv = nn.Conv2d(c_in, channels, kernel_size=3, stride=stride)
            layers += [conv, FRN(channels, compiled=compiled)]
            c_in = channels
        self.compiled = compiled
        self.convs = nn.Sequential(*layers)
        c, h, w = self.conv_output_shape((image_size, image_size))
        self.linear = nn.Linear(c * h * w, feature_dim)
        self.norm = nn.LayerNorm(feature_dim)
        self.feature_dim = feature_dim
        glorot_init_(self)

    def conv_output_shape(self, hw: tuple[int, int]) -> tuple[int, int, int]:
        """``(C, H, W)`` of the conv stack's output for an input of spatial size ``hw``."""
        h, w = hw
        channels = 0
        for layer in self.convs:
            if isinstance(layer, nn.Conv2d):
                h = (h - 3) // layer.stride[0] + 1
                w = (w - 3) // layer.stride[1] + 1
                channels = layer.out_channels
        return channels, h, w

    def input_dtype(self, device: torch.device) -> torch.dtype:
        """The dtype the first convolution computes in on ``device`` (bf16 under bf16 autocast)."""
        if torch.is_autocast_enabled(device.type):
            return torch.get_autocast_dtype(device.type)
        return torch.float32

    def units(self, pixels: torch.Tensor, channels_last: bool) -> torch.Tensor:
        """Pixels ``(B, C, H, W)`` in [0, 255] -> the input of :meth:`forward_units`.

        ``pixels / 255`` in :meth:`input_dtype`, channels_last when ``channels_last``.
        """
        compiled = self.compiled and pixels.shape[0] > 1
        prepare = compiled_fn(unit_pixels) if compiled else unit_pixels
        return prepare(pixels, self.input_dtype(pixels.device), channels_last)

    def forward_units(self, units: torch.Tensor) -> torch.Tensor:
        """``(B, C, 84, 84)`` unit pixels (see :meth:`units`) -> features ``(B, 50)`` float32.

        A channels_last conv output is flattened in its memory order (H, W, C) and multiplied by the
        linear layer's weight permuted to that order: the same features as flattening in (C, H, W)
        order, without copying the activations.
        """
        h = self.convs(units)
        weight = self.linear.weight
        if h.dim() == 4 and h.shape[0] > 1 and h.is_contiguous(memory_format=torch.channels_last):
            c, hh, ww = h.shape[1:]
            h = h.permute(0, 2, 3, 1).reshape(h.shape[0], -1)
            weight = weight.view(-1, c, hh, ww).permute(0, 2, 3, 1).reshape(weight.shape[0], -1)
        else:
            h = h.flatten(1)
        return self.norm(nn.functional.linear(h, weight, self.linear.bias).float())

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        """``(B, C, 84, 84)`` in [0, 255] (uint8 or float) -> ``(B, 50)``."""
        channels_last = pixels.is_contiguous(memory_format=torch.channels_last)
        return self.forward_units(self.units(pixels, channels_last))


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int) -> nn.Sequential:
    """Linear/ReLU stack, Glorot-initialised."""
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), nn.ReLU()]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    return glorot_init_(nn.Sequential(*layers))


def squashed_gaussian_log_prob(
    pre_tanh: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor
) -> torch.Tensor:
    """Log density of ``tanh(u)`` where ``u ~ N(mean, exp(log_std)^2)``, at ``u = pre_tanh``.

    Uses ``log(1 - tanh(u)^2) = 2 * (log 2 - u - softplus(-2u))`` for stability.

    Args:
        pre_tanh, mean, log_std: ``(B, A)``.

    Returns:
        ``(B,)`` log densities (summed over the action dimensions).
    """
    normal = -0.5 * ((pre_tanh - mean) / log_std.exp()).pow(2) - log_std - 0.5 * math.log(2 * math.pi)
    correction = 2.0 * (math.log(2.0) - pre_tanh - nn.functional.softplus(-2.0 * pre_tanh))
    return (normal - correction).sum(-1)


class Actor(nn.Module):
    """Features ``(B, F)`` -> a tanh-squashed Gaussian over actions in [-1, 1]^A.

    ``log_std_bounds=None`` is the released code (std = exp(raw), no clamp); a ``(low, high)`` pair
    clamps the raw log std (a documented option).
    """

    def __init__(
        self,
        feature_dim: int,
        action_dim: int,
        hidden: tuple[int, ...] = (256, 256),
        log_std_bounds: tuple[float, float] | None = None,
    ) -> None:
        super().__init__()
        self.net = mlp(feature_dim, hidden, 2 * action_dim)
        self.log_std_bounds = log_std_bounds

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, F)`` -> mean ``(B, A)`` and log std ``(B, A)`` of the pre-tanh Gaussian."""
        mean, log_std = self.net(features).float().chunk(2, dim=-1)
        if self.log_std_bounds is not None:
            log_std = log_std.clamp(*self.log_std_bounds)
        return mean, log_std

    def sample(
        self, features: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterized action ``(B, A)`` and its log probability ``(B,)``."""
        mean, log_std = self(features)
        noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        pre_tanh = mean + log_std.exp() * noise
        return torch.tanh(pre_tanh), squashed_gaussian_log_prob(pre_tanh, mean, log_std)

    def deterministic(self, features: torch.Tensor) -> torch.Tensor:
        """The evaluation action ``tanh(mean)``, ``(B, A)``."""
        return torch.tanh(self(features)[0])


class TwinCritic(nn.Module):
    """Two Q networks on ``[feature, action]``: ``(B, F), (B, A) -> (B,), (B,)``."""

    def __init__(self, feature_dim: int, action_dim: int, hidden: tuple[int, ...] = (256, 256)) -> None:
        super().__init__()
        self.q1 = mlp(feature_dim + action_dim, hidden, 1)
        self.q2 = mlp(feature_dim + action_dim, hidden, 1)

    def forward(self, features: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both Q values, ``(B,)`` each."""
        x = torch.cat([features, action.to(features.dtype)], dim=-1)
        return self.q1(x).squeeze(-1).float(), self.q2(x).squeeze(-1).float()
