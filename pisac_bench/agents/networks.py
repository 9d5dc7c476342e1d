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
    "frn_apply",
    "frn_grad_input",
    "frn_grad_sums",
    "frn_inv_rms",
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


# FRN + TLU in four kernels, two for the forward pass and two for the backward. Per sample n and
# channel c, with x_hat = x * r, r = rsqrt(mean_HW(x^2) + eps), y = gamma x_hat + beta and
# out = max(y, tau), the mask m = out > tau and g the gradient of out:
#   d gamma = sum_{n,HW} m g x_hat,  d beta = sum_{n,HW} m g,  d tau = sum_{n,HW} (1 - m) g,
#   d x     = gamma r (m g - x_hat * mean_HW(m g x_hat)).
# Each kernel is one pass over its inputs; the per-(n, c) statistics are float32 (B, C, 1, 1)
# tensors. The mask is recomputed from the saved output (which the next convolution saves anyway)
# against tau rounded to the output's dtype, in float32, so forward and backward agree on it.


def _wide_dtype(dtype: torch.dtype) -> torch.dtype:
    """The dtype FRN computes its statistics in: float32, or float64 for float64 inputs."""
    return torch.promote_types(dtype, torch.float32)


def _wide(x: torch.Tensor) -> torch.Tensor:
    return x.to(_wide_dtype(x.dtype))


def frn_inv_rms(x: torch.Tensor, eps: float) -> torch.Tensor:
    """``(B, C, H, W)`` -> ``rsqrt(mean_HW(x^2) + eps)``, ``(B, C, 1, 1)`` float32."""
    return torch.rsqrt(_wide(x).square().mean(dim=(2, 3), keepdim=True) + eps)


def frn_apply(
    x: torch.Tensor, scale: torch.Tensor, beta: torch.Tensor, tau: torch.Tensor
) -> torch.Tensor:
    """``max(x * scale + beta, tau)`` in float32, cast to ``x``'s dtype.

    Args:
        x: ``(B, C, H, W)``.
        scale: ``(B, C, 1, 1)`` float32, ``gamma * inv_rms``.
        beta, tau: ``(1, C, 1, 1)`` float32.
    """
    return torch.maximum(_wide(x) * scale + beta, tau).to(x.dtype)


def frn_grad_sums(
    grad_out: torch.Tensor, x: torch.Tensor, out: torch.Tensor, inv_rms: torch.Tensor, tau: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-(sample, channel) sums over H, W of ``m g``, ``m g x_hat`` and ``g``: 3 x ``(B, C, 1, 1)``.

    ``tau``: ``(1, C, 1, 1)`` float32, already rounded to ``out``'s dtype.
    """
    grad_y = torch.where(_wide(out) > tau, _wide(grad_out), 0.0)
    x_hat = _wide(x) * inv_rms
    dims = (2, 3)
    return (
        grad_y.sum(dim=dims, keepdim=True),
        (grad_y * x_hat).sum(dim=dims, keepdim=True),
        _wide(grad_out).sum(dim=dims, keepdim=True),
    )


def frn_grad_input(
    grad_out: torch.Tensor,
    x: torch.Tensor,
    out: torch.Tensor,
    inv_rms: torch.Tensor,
    tau: torch.Tensor,
    gamma: torch.Tensor,
    projection: torch.Tensor,
) -> torch.Tensor:
    """``gamma r (m g - x_hat * projection)`` in float32, cast to ``grad_out``'s dtype.

    ``gamma``, ``tau``: ``(1, C, 1, 1)`` float32; ``projection``: ``(B, C, 1, 1)``, the mean over
    H, W of ``m g x_hat``.
    """
    grad_y = torch.where(_wide(out) > tau, _wide(grad_out), 0.0)
    x_hat = _wide(x) * inv_rms
    return (gamma * inv_rms * (grad_y - x_hat * projection)).to(grad_out.dtype)


def _eager_frn_forward(
    x: torch.Tensor, gamma: torch.Tensor, beta: torch.Tensor, tau: torch.Tensor, eps: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`frn_inv_rms` then :func:`frn_apply` as eager ops with few passes over ``x``.

    A norm (no squared copy) and, in float32, one ``addcmul`` and an in-place clamp.
    """
    hw = x.shape[2] * x.shape[3]
    norm = torch.linalg.vector_norm(x, dim=(2, 3), keepdim=True, dtype=_wide_dtype(x.dtype))
    inv_rms = torch.rsqrt(norm.square() / hw + eps)
    if x.dtype == _wide_dtype(x.dtype):
        out = torch.addcmul(beta, x, gamma * inv_rms)
        return out.clamp_(min=tau), inv_rms
    return frn_apply(x, gamma * inv_rms, beta, tau), inv_rms


def _eager_frn_backward(
    grad_out: torch.Tensor,
    x: torch.Tensor,
    out: torch.Tensor,
    inv_rms: torch.Tensor,
    tau: torch.Tensor,
    gamma: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`frn_grad_sums` and :func:`frn_grad_input` as eager ops sharing ``m g``.

    Returns ``d x`` and the sums of ``m g``, ``m g x_hat`` and ``g`` per (sample, channel).
    """
    dims = (2, 3)
    if x.dtype != _wide_dtype(x.dtype):
        sums = frn_grad_sums(grad_out, x, out, inv_rms, tau)
        projection = sums[1] / (x.shape[2] * x.shape[3])
        return (frn_grad_input(grad_out, x, out, inv_rms, tau, gamma, projection), *sums)
    grad_y = torch.where(out > tau, grad_out, 0.0)
    sum_gy = grad_y.sum(dim=dims, keepdim=True)
    sum_gyx = (grad_y * x).sum(dim=dims, keepdim=True) * inv_rms
    sum_g = grad_out.sum(dim=dims, keepdim=True)
    projection = sum_gyx / (x.shape[2] * x.shape[3])
    # gamma r (m g - x r projection) = (gamma r) m g - (gamma r^2 projection) x
    scale = gamma * inv_rms
    grad_x = grad_y.mul_(scale).addcmul_(x, scale * inv_rms * projection, value=-1.0)
    return grad_x, sum_gy, sum_gyx, sum_g


class _FRNTLUFunction(torch.autograd.Function):
    """:func:`frn_tlu` with a hand-written backward (the four kernels above).

    Saved for backward: the input, the output and the inverse RMS. ``compiled`` runs the kernels
    through ``torch.compile`` (one fused loop each); otherwise they run as eager tensor ops.
    Checked against :func:`frn_tlu` with ``gradcheck``.
    """

    @staticmethod
    def forward(ctx, x, gamma, beta, tau, eps, compiled=False):  # type: ignore[override]
        shape = (1, -1, 1, 1)
        wide = _wide_dtype(x.dtype)
        gamma4, beta4 = gamma.detach().to(wide).view(shape), beta.detach().to(wide).view(shape)
        tau4 = tau.detach().view(shape).to(x.dtype).to(wide)  # as the output's dtype rounds it
        if compiled:
            inv_rms = _compiled(frn_inv_rms)(x, eps)
            out = _compiled(frn_apply)(x, gamma4 * inv_rms, beta4, tau4)
        else:
            out, inv_rms = _eager_frn_forward(x, gamma4, beta4, tau4, eps)
        ctx.save_for_backward(x, out, inv_rms, gamma, tau4)
        ctx.compiled = compiled
        return out

    @staticmethod
    def backward(ctx, grad_out):  # type: ignore[override]
        x, out, inv_rms, gamma, tau4 = ctx.saved_tensors
        gamma4 = gamma.detach().to(_wide_dtype(x.dtype)).view(1, -1, 1, 1)
        if ctx.compiled:
            sum_gy, sum_gyx, sum_g = _compiled(frn_grad_sums)(grad_out, x, out, inv_rms, tau4)
            projection = sum_gyx / (x.shape[2] * x.shape[3])
            grad_x = _compiled(frn_grad_input)(grad_out, x, out, inv_rms, tau4, gamma4, projection)
        else:
            grad_x, sum_gy, sum_gyx, sum_g = _eager_frn_backward(grad_out, x, out, inv_rms, tau4, gamma4)
        dims, cast = (0, 2, 3), gamma.dtype
        grad_gamma = sum_gyx.sum(dim=dims).to(cast)
        grad_beta = sum_gy.sum(dim=dims).to(cast)
        grad_tau = (sum_g - sum_gy).sum(dim=dims).to(cast)
        return grad_x, grad_gamma, grad_beta, grad_tau, None, None


class FRN(nn.Module):
    """FRN + TLU with per-channel gamma=1, beta=0, tau=0 at init (see :func:`frn_tlu`).

    ``compiled=True`` runs batches of more than one sample through the ``torch.compile`` kernels
    (one fused loop per kernel) instead of eager tensor ops; single observations (acting) stay
    eager.
    """

    def __init__(self, channels: int, eps: float = 1e-6, compiled: bool = False) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.ones(channels))
        self.beta = nn.Parameter(torch.zeros(channels))
        self.tau = nn.Parameter(torch.zeros(channels))
        self.eps = eps
        self.compiled = compiled

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, H, W) -> (B, C, H, W)``, same dtype and memory format."""
        compiled = self.compiled and x.shape[0] > 1
        return _FRNTLUFunction.apply(x, self.gamma, self.beta, self.tau, self.eps, compiled)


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
        prepare = _compiled(unit_pixels) if compiled else unit_pixels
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
