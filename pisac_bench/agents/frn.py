"""Filter Response Normalization + Thresholded Linear Unit, the conv encoder's normalization.

:func:`frn_tlu` is the reference formula; :class:`FRN` computes it in four one-pass kernels with a
hand-written backward (eager tensor ops, or fused by ``torch.compile``), checked against it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import nn

__all__ = [
    "FRN",
    "compiled_fn",
    "frn_apply",
    "frn_grad_input",
    "frn_grad_sums",
    "frn_inv_rms",
    "frn_tlu",
]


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


_COMPILED: dict[str, Callable[..., Any]] = {}


def compiled_fn(fn: Callable[..., Any]) -> Callable[..., Any]:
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
        with _autocast_off(x):
            if compiled:
                inv_rms = compiled_fn(frn_inv_rms)(x, eps)
                out = compiled_fn(frn_apply)(x, gamma4 * inv_rms, beta4, tau4)
            else:
                out, inv_rms = _eager_frn_forward(x, gamma4, beta4, tau4, eps)
        ctx.save_for_backward(x, out, inv_rms, gamma, tau4)
        ctx.compiled = compiled
        return out

    @staticmethod
    def backward(ctx, grad_out):  # type: ignore[override]
        x, out, inv_rms, gamma, tau4 = ctx.saved_tensors
        gamma4 = gamma.detach().to(_wide_dtype(x.dtype)).view(1, -1, 1, 1)
        with _autocast_off(x):
            if ctx.compiled:
                sum_gy, sum_gyx, sum_g = compiled_fn(frn_grad_sums)(grad_out, x, out, inv_rms, tau4)
                projection = sum_gyx / (x.shape[2] * x.shape[3])
                grad_x = compiled_fn(frn_grad_input)(grad_out, x, out, inv_rms, tau4, gamma4, projection)
            else:
                grad_x, sum_gy, sum_gyx, sum_g = _eager_frn_backward(
                    grad_out, x, out, inv_rms, tau4, gamma4
                )
        dims, cast = (0, 2, 3), gamma.dtype
        grad_gamma = sum_gyx.sum(dim=dims).to(cast)
        grad_beta = sum_gy.sum(dim=dims).to(cast)
        grad_tau = (sum_g - sum_gy).sum(dim=dims).to(cast)
        return grad_x, grad_gamma, grad_beta, grad_tau, None, None


def _autocast_off(x: torch.Tensor) -> torch.autocast:
    """Autocast off on ``x``'s device, for the FRN kernels.

    The kernels pick their dtypes themselves (statistics in float32, outputs in the input's
    dtype); CUDA autocast's op lists would otherwise run them in float32 throughout (bf16's memory
    traffic lost, and other numerics than on the CPU).
    """
    return torch.autocast(device_type=x.device.type, enabled=False)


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
