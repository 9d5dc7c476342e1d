"""Random shift: within +-4 pixels, one shift per stack, symmetric borders, vectorized."""

import numpy as np
import pytest
import torch
from gymnasium import spaces

from pisac_bench.agents import PixelSAC
from pisac_bench.agents.augment import random_shift, shift_images


def _coordinate_stacks(n):
    """Stacks whose frames encode (row, col, frame index) in their 3 channels."""
    rows = torch.arange(84.0)[:, None].expand(84, 84)
    cols = torch.arange(84.0)[None, :].expand(84, 84)
    frames = [torch.stack([rows, cols + 100 * k, torch.full((84, 84), float(k))]) for k in range(3)]
    return torch.cat(frames).expand(n, 9, 84, 84).clone()


def _recovered_shifts(out):
    """(N, 3 frames, 2) shifts read off an interior pixel of each frame."""
    dy = out[:, 0::3, 10, 10] - 10
    dx = out[:, 1::3, 10, 10] - 10 - 100 * torch.arange(3.0)
    return torch.stack([dy, dx], dim=-1)


def test_shifts_in_range_and_shared_by_the_frames_of_a_stack():
    images = _coordinate_stacks(512)
    out = random_shift(images, pad=4, generator=torch.Generator().manual_seed(0))
    shifts = _recovered_shifts(out)
    assert shifts.abs().max() <= 4
    assert torch.equal(shifts[:, 0], shifts[:, 1]) and torch.equal(shifts[:, 1], shifts[:, 2])
    # All 81 offsets occur, so the range is [-4, 4] on both axes, not smaller.
    assert len({tuple(s) for s in shifts[:, 0].tolist()}) == 81


def test_borders_are_symmetric_padding():
    images = torch.randint(0, 256, (6, 9, 84, 84), dtype=torch.uint8)
    shifts = torch.tensor([[-4, -4], [4, 4], [0, 0], [-4, 3], [2, -1], [4, -4]])
    out = shift_images(images, shifts)
    padded = np.pad(images.numpy(), ((0, 0), (0, 0), (4, 4), (4, 4)), mode="symmetric")
    for i, (dy, dx) in enumerate(shifts.tolist()):
        expected = padded[i, :, 4 + dy : 4 + dy + 84, 4 + dx : 4 + dx + 84]
        np.testing.assert_array_equal(out[i].numpy(), expected)
    assert out.dtype == torch.uint8


def test_bad_shifts_rejected():
    with pytest.raises(ValueError, match=r"\[-4, 4\]"):
        shift_images(torch.zeros(1, 3, 8, 8), torch.tensor([[5, 0]]))


def test_window_stacks_get_independent_shifts():
    agent = PixelSAC(spaces.Box(0, 255, (9, 84, 84), np.uint8), spaces.Box(-1, 1, (1,)), seed=0)
    window = _coordinate_stacks(64 * 5).view(64, 5, 9, 84, 84)
    out = agent.augment_window(window)
    shifts = _recovered_shifts(out.flatten(0, 1))[:, 0].view(64, 5, 2)
    differs = (shifts != shifts[:, :1]).any(-1).any(-1)
    assert differs.float().mean() > 0.9
    off = PixelSAC(
        spaces.Box(0, 255, (9, 84, 84), np.uint8), spaces.Box(-1, 1, (1,)), seed=0, augment=False
    )
    assert torch.equal(off.augment_window(window), window)
