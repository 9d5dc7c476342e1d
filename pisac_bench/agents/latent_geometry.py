"""Where the CEB heads put their codes: distances between unit-variance Gaussians, in nats.

PI-SAC's heads give every sample a Gaussian ``N(mean, I)`` over the 50-d ``z``. Between two such
Gaussians the KL divergence is half the squared distance of their means,
``KL(N(p, I) || N(q, I)) = |p - q|^2 / 2`` nats, so the CEB bounds read as distances:

- the logged ``I(X;Z|Y)`` bound ``log e(z|x0) - log b(z|y)`` is a one-sample estimate of
  ``KL(e(z|x0) || b(z|y))`` (its mean over the noise);
- CatGen tells sample ``i``'s target from the batch's other targets ``j`` by how much nearer
  ``b(z|y_i)`` is to ``z_i`` than ``b(z|y_j)``: the KL from a target's code to its nearest other
  target in the batch (:func:`nearest_other_kl`) is its margin;
- the forward-smoothing target ``y1`` is the stack one agent step after ``y0``;
  ``KL(b(z|y0) || b(z|y1))`` (:func:`unit_gaussian_kl`) is how far that one step moves the target's
  code. Where it nears the margin, ``z`` no longer tells ``y1`` from its neighbours.

The noise has standard deviation 1, so the codes' size against it (:func:`code_rms`) is the
heads' signal-to-noise ratio; the heads' BatchNorm has a learned scale, so it can grow with training.
Shapes: ``K`` batch size, ``Z`` latent size.
"""

from __future__ import annotations

import torch

__all__ = ["code_rms", "nearest_other_kl", "unit_gaussian_kl"]


def unit_gaussian_kl(mean_p: torch.Tensor, mean_q: torch.Tensor) -> torch.Tensor:
    """``KL(N(mean_p, I) || N(mean_q, I)) = |mean_p - mean_q|^2 / 2`` in nats.

    Args:
        mean_p: ``(K, Z)``.
        mean_q: ``(K, Z)``.

    Returns:
        ``(K,)``.

    >>> unit_gaussian_kl(torch.tensor([[0.0, 0.0]]), torch.tensor([[3.0, 4.0]]))
    tensor([12.5000])
    """
    if mean_p.shape != mean_q.shape:
        raise ValueError(f"shapes must agree, got {tuple(mean_p.shape)} and {tuple(mean_q.shape)}")
    return 0.5 * (mean_p - mean_q).pow(2).sum(-1)


def nearest_other_kl(means: torch.Tensor) -> torch.Tensor:
    """Per row ``i``, ``min over j != i`` of ``KL(N(means_i, I) || N(means_j, I))`` in nats.

    Args:
        means: ``(K, Z)``, ``K >= 2``.

    Returns:
        ``(K,)``.

    >>> nearest_other_kl(torch.tensor([[0.0], [1.0], [3.0]]))
    tensor([0.5000, 0.5000, 2.0000])
    """
    if means.dim() != 2 or means.shape[0] < 2:
        raise ValueError(f"expected (K, Z) means with K >= 2, got {tuple(means.shape)}")
    squared = (means[:, None, :] - means[None, :, :]).pow(2).sum(-1)  # (K, K)
    squared.fill_diagonal_(float("inf"))
    return 0.5 * squared.min(dim=1).values


def code_rms(means: torch.Tensor) -> torch.Tensor:
    """The root mean square of ``means`` ``(K, Z)`` over the batch and the latent: a scalar.

    In units of the noise's standard deviation (1).

    >>> code_rms(torch.tensor([[3.0, -3.0], [3.0, 3.0]]))
    tensor(3.)
    """
    return means.pow(2).mean().sqrt()
