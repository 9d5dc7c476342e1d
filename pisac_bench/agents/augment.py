"""Random-shift augmentation: symmetric padding of 4 pixels, then a random crop back to size.

One shift per image (an image is one frame stack, so its frames share the shift); independent across
the images of a batch, and so across the stacks of a window once they are flattened into the batch.
Vectorized: one gather for the whole batch, on the images' device.
"""

from __future__ import annotations

import torch

__all__ = ["random_shift", "shift_images", "symmetric_index"]


def symmetric_index(positions: torch.Tensor, size: int) -> torch.Tensor:
    """Source index of each padded coordinate under symmetric (edge-included mirror) padding.

    ``-1 -> 0, -2 -> 1, size -> size - 1, size + 1 -> size - 2``, as numpy's ``mode="symmetric"``.
    Valid for padding up to ``size``.

    Example:
        >>> symmetric_index(torch.arange(-2, 6), 4).tolist()
        [1, 0, 0, 1, 2, 3, 3, 2]
    """
    below = positions < 0
    above = positions >= size
    out = torch.where(below, -positions - 1, positions)
    return torch.where(above, 2 * size - positions - 1, out)


def shift_images(images: torch.Tensor, shifts: torch.Tensor, pad: int = 4) -> torch.Tensor:
    """Crop each padded image at its own offset.

    Args:
        images: ``(N, C, H, W)``.
        shifts: ``(N, 2)`` integer offsets ``(dy, dx)`` in ``[-pad, pad]``; output pixel ``(i, j)``
            is the padded image's pixel ``(i + dy, j + dx)``, i.e. source ``(i + dy, j + dx)``
            mirrored back inside.
        pad: the padding width.

    Returns:
        ``(N, C, H, W)``, same dtype.
    """
    n, c, h, w = images.shape
    if shifts.shape != (n, 2):
        raise ValueError(f"shifts must be ({n}, 2), got {tuple(shifts.shape)}")
    if shifts.abs().max() > pad:
        raise ValueError(f"shifts must lie in [-{pad}, {pad}]")
    device = images.device
    rows = symmetric_index(torch.arange(h, device=device) + shifts[:, :1], h)  # (N, H)
    cols = symmetric_index(torch.arange(w, device=device) + shifts[:, 1:], w)  # (N, W)
    batch = torch.arange(n, device=device)[:, None, None]
    # Advanced indexing puts the indexed dims first: (N, H, W, C) -> (N, C, H, W).
    out = images.permute(0, 2, 3, 1)[batch, rows[:, :, None], cols[:, None, :]]
    return out.permute(0, 3, 1, 2).contiguous()


def random_shift(
    images: torch.Tensor, pad: int = 4, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Shift each image ``(N, C, H, W)`` by its own uniform offset in ``[-pad, pad]^2``."""
    shifts = torch.randint(
        -pad, pad + 1, (images.shape[0], 2), generator=generator, device=images.device
    )
    return shift_images(images, shifts, pad)
