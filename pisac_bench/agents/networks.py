"""Networks of the reference agents, as the PI-SAC paper's appendix and released code build them.

- :class:`ConvEncoder`: 4 conv layers 3x3, 32 channels, strides 2,1,1,1, no padding
  (84 -> 41 -> 39 -> 37 -> 35), each followed by FRN + TLU; flatten (39200) -> linear 50 -> LayerNorm.
- :class:`Actor`: MLP 256-256 ReLU -> mean and std of a tanh-squashed Gaussian, std = exp(raw).
- :class:`TwinCritic`: two MLPs 256-256 ReLU on [feature, action].
- Glorot-uniform weights and zero biases everywhere, the critic's last layer included.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

import torch
from torch import nn

__all__ = [
    "FRN",
    "Actor",
    "ConvEncoder",
    "TwinCritic",
    "frn_tlu",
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


def frn_tlu(
    x: torch.Tensor, gamma: torch.Tensor, beta: torch.Tensor, tau: torch.Tensor, eps: float = 1e-6
) -> torch.Tensor:
    """Filter Response Normalization followed by a Thresholded Linear Unit.

    ``y = max(gamma * x / sqrt(mean_{H,W}(x^2) + eps) + beta, tau)``, per sample and channel.

    Args:
        x: ``(B, C, H, W)``.
        gamma, beta, tau: ``(C,)`` learnable parameters.
        eps: fixed epsilon (the released code does not learn it).

    Returns:
        ``(B, C, H, W)``.
    """
    nu2 = x.pow(2).mean(dim=(2, 3), keepdim=True)
    x = x * torch.rsqrt(nu2 + eps)
    shape = (1, -1, 1, 1)
    return torch.maximum(gamma.view(shape) * x + beta.view(shape), tau.view(shape))


def unit_pixels(pixels: torch.Tensor, dtype: torch.dtype, channels_last: bool) -> torch.Tensor:
    """``(B, C, H, W)`` in [0, 255] -> ``pixels / 255`` in float32, then cast to ``dtype``.

    ``dtype`` is the one the first conv computes in (bfloat16 under bf16 autocast), so the conv does
    not cast its input again; the result is channels_last when ``channels_last``.
    """
    x = (pixels.float() / 255.0).to(dtype)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    return x


_COMPILED: dict[str, Callable[..., Any]] = {}


def _compiled(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``torch.compile(fn)`` for a pure tensor function, made once per process on first use.

    Only functions of tensors (no modules) are compiled, so the guards depend on shapes, dtypes and
    grad mode alone, and the online, target and backward encoders share the kernels.
    """
    if fn.__name__ not in _COMPILED:
        _COMPILED[fn.__name__] = torch.compile(fn, dynamic=True)
    return _COMPILED[fn.__name__]


class _FRNTLUFunction(torch.autograd.Function):
    """:func:`frn_tlu` with a hand-written backward: fewer passes over the activations.

    Saved for backward: the normalized input, the inverse RMS and the TLU mask, instead of every
    intermediate autograd would keep. Checked against :func:`frn_tlu` with ``gradcheck``.
    """

    @staticmethod
    def forward(ctx, x, gamma, beta, tau, eps):  # type: ignore[override]
        shape = (1, -1, 1, 1)
        inv_rms = torch.rsqrt(x.square().mean(dim=(2, 3), keepdim=True) + eps)
        x_hat = x * inv_rms
        tau_b = tau.view(shape).to(x.dtype)
        out = torch.addcmul(beta.view(shape).to(x.dtype), x_hat, gamma.view(shape).to(x.dtype))
        out = torch.maximum(out, tau_b)
        ctx.save_for_backward(x_hat, inv_rms, out, gamma, tau)
        return out

    @staticmethod
    def backward(ctx, grad_out):  # type: ignore[override]
        x_hat, inv_rms, out, gamma, tau = ctx.saved_tensors
        shape = (1, -1, 1, 1)
        # out > tau exactly where y = gamma * x_hat + beta > tau (elsewhere out == tau).
        grad_y = grad_out * (out > tau.view(shape).to(out.dtype))
        dims, cast = (0, 2, 3), gamma.dtype
        # Reductions over bf16 accumulate in float32 inside torch; only the (C,) results are cast.
        grad_tau = (grad_out.sum(dim=dims) - grad_y.sum(dim=dims)).to(cast)
        grad_beta = grad_y.sum(dim=dims).to(cast)
        grad_gamma = (grad_y * x_hat).sum(dim=dims).to(cast)
        grad_x_hat = grad_y * gamma.view(shape).to(grad_y.dtype)
        projection = (grad_x_hat * x_hat).mean(dim=(2, 3), keepdim=True)
        grad_x = inv_rms * (grad_x_hat - x_hat * projection)
        return grad_x, grad_gamma, grad_beta, grad_tau, None


class FRN(nn.Module):
    """FRN + TLU with per-channel gamma=1, beta=0, tau=0 at init (see :func:`frn_tlu`).

    ``compiled=True`` runs batches of more than one sample through ``torch.compile(frn_tlu)``
    (fused forward and backward kernels) instead of the hand-written backward; single observations
    (acting) stay eager.
    """

    def __init__(self, channels: int, eps: float = 1e-6, compiled: bool = False) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.ones(channels))
        self.beta = nn.Parameter(torch.zeros(channels))
        self.tau = nn.Parameter(torch.zeros(channels))
        self.eps = eps
        self.compiled = compiled

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, H, W) -> (B, C, H, W)``."""
        if self.compiled and x.shape[0] > 1:
            cast = x.dtype
            return _compiled(frn_tlu)(
                x, self.gamma.to(cast), self.beta.to(cast), self.tau.to(cast), self.eps
            )
        return _FRNTLUFunction.apply(x, self.gamma, self.beta, self.tau, self.eps)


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

    def forward_conv(self, pixels: torch.Tensor) -> torch.Tensor:
        """``(B, C, 84, 84)`` uint8 or float in [0, 255] -> ``(B, 32, 35, 35)``.

        ``compiled``: the input scaling and the FRN+TLU layers of batches run as compiled kernels
        (``torch.compile``), the convolutions as they are.
        """
        device = pixels.device.type
        dtype = torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else torch.float32
        channels_last = pixels.is_contiguous(memory_format=torch.channels_last)
        prepare = _compiled(unit_pixels) if self.compiled and pixels.shape[0] > 1 else unit_pixels
        return self.convs(prepare(pixels, dtype, channels_last))

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        """``(B, C, 84, 84)`` -> ``(B, 50)``."""
        h = self.forward_conv(pixels).flatten(1)
        return self.norm(self.linear(h).float())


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
