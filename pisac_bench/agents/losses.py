"""The agents' math as pure functions: SAC targets and losses, the CEB terms, EMA updates.

Shapes: ``B`` batch size, ``A`` action size, ``Z`` latent size. Log densities are in nats.
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = [
    "actor_loss",
    "catgen",
    "ceb_loss",
    "ceb_residual",
    "critic_loss",
    "ema_update_",
    "generative_prediction_loss",
    "sac_critic_target",
    "temperature_loss",
    "unit_gaussian_log_prob",
]


def _check_same_shape(**tensors: torch.Tensor) -> None:
    shapes = {name: tuple(t.shape) for name, t in tensors.items()}
    if len(set(shapes.values())) != 1:
        raise ValueError(f"shapes must agree, got {shapes}")


def sac_critic_target(
    rewards: torch.Tensor,
    discounts: torch.Tensor,
    next_q1: torch.Tensor,
    next_q2: torch.Tensor,
    next_log_prob: torch.Tensor,
    alpha: torch.Tensor | float,
    gamma: float = 0.99,
) -> torch.Tensor:
    """Soft Bellman target ``r + gamma * d * (min(Q1', Q2') - alpha * log pi(a'|s'))``.

    ``d`` is 0 only after a termination; a time-limit truncation has ``d = 1`` and bootstraps.
    The result is detached.

    Args:
        rewards, discounts, next_q1, next_q2, next_log_prob: ``(B,)``.
        alpha: the temperature (scalar).
        gamma: the discount factor per agent step.

    Returns:
        ``(B,)``.
    """
    _check_same_shape(
        rewards=rewards,
        discounts=discounts,
        next_q1=next_q1,
        next_q2=next_q2,
        next_log_prob=next_log_prob,
    )
    soft_value = torch.minimum(next_q1, next_q2) - alpha * next_log_prob
    return (rewards + gamma * discounts * soft_value).detach()


def critic_loss(q1: torch.Tensor, q2: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``0.5 * (mean((Q1 - y)^2) + mean((Q2 - y)^2))``; ``q1, q2, target``: ``(B,)``; a scalar."""
    _check_same_shape(q1=q1, q2=q2, target=target)
    target = target.detach()
    return 0.5 * ((q1 - target).pow(2).mean() + (q2 - target).pow(2).mean())


def actor_loss(
    log_prob: torch.Tensor, q1: torch.Tensor, q2: torch.Tensor, alpha: torch.Tensor | float
) -> torch.Tensor:
    """``mean(alpha * log pi(a|s) - min(Q1, Q2)(s, a))``; inputs ``(B,)``, alpha detached; a scalar."""
    _check_same_shape(log_prob=log_prob, q1=q1, q2=q2)
    alpha = alpha.detach() if isinstance(alpha, torch.Tensor) else alpha
    return (alpha * log_prob - torch.minimum(q1, q2)).mean()


def temperature_loss(
    log_alpha: torch.Tensor, log_prob: torch.Tensor, target_entropy: float
) -> torch.Tensor:
    """``mean(log_alpha * (-log pi - H))`` with ``log pi`` ``(B,)`` detached; a scalar.

    The target entropy ``H`` of the released code is ``-dim(A) / 2``.
    """
    return (log_alpha * (-log_prob.detach() - target_entropy)).mean()


@torch.no_grad()
def ema_update_(target: nn.Module, online: nn.Module, tau: float) -> None:
    """In place: every parameter and buffer ``target <- (1 - tau) * target + tau * online``.

    The parameters go through one ``torch._foreach_lerp_`` (one fused launch per dtype and device on
    a GPU instead of one per tensor; the same per-element ``lerp`` as ``Tensor.lerp_``).
    """
    targets: list[torch.Tensor] = list(target.parameters())
    onlines: list[torch.Tensor] = list(online.parameters())
    if len(targets) != len(onlines):
        raise ValueError(f"{len(targets)} target parameters against {len(onlines)} online ones")
    if targets:
        torch._foreach_lerp_(targets, onlines, tau)
    for b_target, b_online in zip(target.buffers(), online.buffers(), strict=True):
        if b_target.dtype.is_floating_point:
            b_target.lerp_(b_online, tau)
        else:
            b_target.copy_(b_online)


def unit_gaussian_log_prob(z: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
    """``log N(z; mean, I)``; ``z, mean``: ``(..., Z)``; returns ``(...)``."""
    dim = z.shape[-1]
    return -0.5 * (z - mean).pow(2).sum(-1) - 0.5 * dim * math.log(2 * math.pi)


def ceb_residual(
    z: torch.Tensor, forward_mean: torch.Tensor, backward_mean: torch.Tensor
) -> torch.Tensor:
    """``log e(z|x) - log b(z|y)`` for unit-variance Gaussians; the I(X;Z|Y) bound per sample.

    Args:
        z: ``(B, Z)`` samples of ``e(z|x)``.
        forward_mean: ``(B, Z)`` means of ``e(z|x)``.
        backward_mean: ``(B, Z)`` means of ``b(z|y)``.

    Returns:
        ``(B,)``.
    """
    _check_same_shape(z=z, forward_mean=forward_mean, backward_mean=backward_mean)
    return unit_gaussian_log_prob(z, forward_mean) - unit_gaussian_log_prob(z, backward_mean)


def catgen(z: torch.Tensor, backward_means: torch.Tensor) -> torch.Tensor:
    """The CatGen term, a contrastive lower bound of I(Y;Z) per sample (at most ``log K``).

    ``catgen_i = log softmax_j(log b(z_i | y_j))[j = i] + log K``, with the ``K`` backward means of
    the batch as the candidates.

    Args:
        z: ``(K, Z)``.
        backward_means: ``(K, Z)``, row ``j`` the mean of ``b(z | y_j)``.

    Returns:
        ``(K,)``.
    """
    _check_same_shape(z=z, backward_means=backward_means)
    k = z.shape[0]
    logits = unit_gaussian_log_prob(z[:, None, :], backward_means[None, :, :])  # (K, K)
    return torch.log_softmax(logits, dim=1).diagonal() + math.log(k)


def ceb_loss(
    residual_y0: torch.Tensor,
    catgen_y0: torch.Tensor,
    residual_y1: torch.Tensor,
    beta: float,
    smoothing_weight: float,
) -> torch.Tensor:
    """PI-SAC's CEB loss, mean over the batch: ``beta*res0 - catgen0 + w*beta*res1``.

    Args:
        residual_y0: ``(B,)`` ``log e(z|x0) - log b(z|y0)``.
        catgen_y0: ``(B,)`` CatGen of ``z`` against the ``y0`` backward means.
        residual_y1: ``(B,)`` ``log e(z|x0) - log b(z|y1)`` (forward smoothing).
        beta: compression weight (0.01; 0 is uncompressed).
        smoothing_weight: ``w`` (0.6 in the released code; 0 is the paper's equation).

    Returns:
        A scalar.
    """
    _check_same_shape(residual_y0=residual_y0, catgen_y0=catgen_y0, residual_y1=residual_y1)
    per_sample = beta * residual_y0 - catgen_y0 + smoothing_weight * beta * residual_y1
    return per_sample.mean()


def generative_prediction_loss(
    pixels: torch.Tensor,
    target_pixels: torch.Tensor,
    rewards: torch.Tensor,
    target_rewards: torch.Tensor,
) -> torch.Tensor:
    """The released generative CEB's prediction loss of ``y0`` and ``r0``, per sample.

    Keras' ``mean_squared_error`` averages over the last axis, and the released code then sums the
    pixel errors over height and width: ``sum_HW mean_C (pixels - target)^2 + mean_R (rewards -
    target)^2``, i.e. the pixel SSE / C plus the reward SSE / R.

    Args:
        pixels, target_pixels: ``(B, C, H, W)`` in [0, 1].
        rewards, target_rewards: ``(B, R)``.

    Returns:
        ``(B,)``.

    Example:
        >>> p, t = torch.ones(1, 2, 1, 2), torch.zeros(1, 2, 1, 2)
        >>> generative_prediction_loss(p, t, torch.tensor([[3.0, 1.0]]), torch.zeros(1, 2))
        tensor([7.])
    """
    _check_same_shape(pixels=pixels, target_pixels=target_pixels)
    _check_same_shape(rewards=rewards, target_rewards=target_rewards)
    pixel_term = (pixels - target_pixels).pow(2).mean(dim=1).sum(dim=(1, 2))
    return pixel_term + (rewards - target_rewards).pow(2).mean(dim=1)
