"""Random-shift augmentation: symmetric padding of 4 pixels, then a random crop back to size.

One shift per image (an image is one frame stack, so its frames share the shift); independent across
the images of a batch, and so across the stacks of a window once they are flattened into the batch.

Vectorized, on the images' device, and exact (every output pixel is one input pixel). The crop is
two copies of whole rows, never a per-pixel gather:

1. pad the width only (symmetric, ``pad`` columns each side), in the output's memory layout;
2. view the padded images as a bank of every contiguous run of ``W`` pixels (``W * C`` values for
   channels_last) with ``as_strided``, and ``index_select`` one run per output row: the row
   ``sym(i + dy)`` of the source (the height's mirror is a choice of row), starting at ``dx + pad``.
"""

from __future__ import annotations

import torch

__all__ = ["draw_shifts", "random_shift", "shift_images", "symmetric_index"]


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


def _pad_width(images: torch.Tensor, pad: int, channels_last: bool) -> torch.Tensor:
    """Symmetric padding of the width, in the output's memory order.

    ``(N, C, H, W)`` -> ``(N, C, H, W + 2 pad)``, or ``(N, H, W + 2 pad, C)`` when ``channels_last``.
    """
    if channels_last:
        images = images.permute(0, 2, 3, 1)  # (N, H, W, C), the memory order of the output
    axis = 2 if channels_last else 3
    w = images.shape[axis]
    left = images.narrow(axis, 0, pad).flip(axis)
    right = images.narrow(axis, w - pad, pad).flip(axis)
    return torch.cat([left, images, right], dim=axis)


def shift_images(
    images: torch.Tensor,
    shifts: torch.Tensor,
    pad: int = 4,
    channels_last: bool = False,
    validate: bool = True,
) -> torch.Tensor:
    """Crop each symmetrically padded image at its own offset.

    Args:
        images: ``(N, C, H, W)``.
        shifts: ``(N, 2)`` integer offsets ``(dy, dx)`` in ``[-pad, pad]``; output pixel ``(i, j)``
            is the padded image's pixel ``(i + dy, j + dx)``, i.e. source ``(i + dy, j + dx)``
            mirrored back inside.
        pad: the padding width, at most ``min(H, W)``.
        channels_last: return the result in channels_last memory format (the same values).
        validate: check that the shifts lie in range; the check reads them on the host (a device
            synchronisation on a GPU), so the agents, which draw them in range, skip it.

    Returns:
        ``(N, C, H, W)``, same dtype and device, contiguous in the requested memory format.
    """
    n, c, h, w = images.shape
    if shifts.shape != (n, 2):
        raise ValueError(f"shifts must be ({n}, 2), got {tuple(shifts.shape)}")
    if not 0 <= pad <= min(h, w):
        raise ValueError(f"pad must lie in [0, {min(h, w)}], got {pad}")
    if validate and shifts.numel() and bool(shifts.abs().max() > pad):
        raise ValueError(f"shifts must lie in [-{pad}, {pad}]")
    device = images.device
    shifts = shifts.to(device=device, dtype=torch.long)
    padded = _pad_width(images, pad, channels_last)
    wp = w + 2 * pad
    # Every output row is one run of `run` consecutive values of the padded memory.
    run, row_len = (w * c, wp * c) if channels_last else (w, wp)
    flat = padded.reshape(-1)
    bank = flat.as_strided((flat.numel() - run + 1, run), (1, 1))
    rows = symmetric_index(torch.arange(h, device=device) + shifts[:, :1], h)  # (N, H)
    col = (shifts[:, 1] + pad) * (c if channels_last else 1)  # (N,)
    sample = torch.arange(n, device=device) * (c * h * wp)
    if channels_last:
        starts = sample[:, None] + rows * row_len + col[:, None]  # (N, H)
        out = bank.index_select(0, starts.reshape(-1)).view(n, h, w, c)
        return out.permute(0, 3, 1, 2)
    channel = torch.arange(c, device=device) * (h * wp)
    starts = sample[:, None, None] + channel[None, :, None] + rows[:, None, :] * row_len
    starts = starts + col[:, None, None]  # (N, C, H)
    return bank.index_select(0, starts.reshape(-1)).view(n, c, h, w)


def draw_shifts(
    n: int, pad: int, generator: torch.Generator | None, device: torch.device
) -> torch.Tensor:
    """``(n, 2)`` uniform integer offsets ``(dy, dx)`` in ``[-pad, pad]``, drawn on ``device``."""
    return torch.randint(-pad, pad + 1, (n, 2), generator=generator, device=device)


def random_shift(
    images: torch.Tensor,
    pad: int = 4,
    generator: torch.Generator | None = None,
    channels_last: bool = False,
) -> torch.Tensor:
    """Shift each image ``(N, C, H, W)`` by its own uniform offset in ``[-pad, pad]^2``.

    The offsets are drawn on the images' device from ``generator``; nothing synchronises with it.
    """
    shifts = draw_shifts(images.shape[0], pad, generator, images.device)
    return shift_images(images, shifts, pad, channels_last, validate=False)
