"""Random shift: within +-4 pixels, one shift per stack, symmetric borders, vectorized, and the same
crops as a per-pixel gather (the implementation before the row-copy crop)."""

import numpy as np
import pytest
import torch
from gymnasium import spaces

from pisac_bench.agents import PixelSAC
from pisac_bench.agents.augment import random_shift, shift_images, symmetric_index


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


def _gathered_shift(images, shifts, pad=4):
    """The crop as one advanced-indexing gather of every pixel (the earlier implementation)."""
    n, _, h, w = images.shape
    rows = symmetric_index(torch.arange(h) + shifts[:, :1], h)
    cols = symmetric_index(torch.arange(w) + shifts[:, 1:], w)
    batch = torch.arange(n)[:, None, None]
    out = images.permute(0, 2, 3, 1)[batch, rows[:, :, None], cols[:, None, :]]
    return out.permute(0, 3, 1, 2).contiguous()


@pytest.mark.parametrize("channels_last", [False, True])
def test_row_copy_crop_equals_the_per_pixel_gather(channels_last):
    images = torch.randint(0, 256, (300, 9, 84, 84), dtype=torch.uint8)
    shifts = torch.randint(-4, 5, (300, 2), generator=torch.Generator().manual_seed(1))
    out = shift_images(images, shifts, channels_last=channels_last)
    assert torch.equal(out, _gathered_shift(images, shifts))
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    assert out.is_contiguous(memory_format=fmt)
    # A strided view (one stack of a window batch) crops the same.
    window = torch.randint(0, 256, (8, 5, 9, 84, 84), dtype=torch.uint8)
    for k in (0, 3):
        assert torch.equal(
            shift_images(window[:, k], shifts[:8]), _gathered_shift(window[:, k], shifts[:8])
        )


def _pixel_agent(**config):
    space = spaces.Box(0, 255, (9, 84, 84), np.uint8)
    return PixelSAC(space, spaces.Box(-1, 1, (1,)), seed=0, **config)


def test_window_stacks_get_independent_shifts():
    agent = _pixel_agent()
    window = _coordinate_stacks(64 * 5).view(64, 5, 9, 84, 84)
    crops = agent.crop_window(window, range(5))
    shifts = torch.stack([_recovered_shifts(crops[k])[:, 0] for k in range(5)], dim=1)
    differs = (shifts != shifts[:, :1]).any(-1).any(-1)
    assert differs.float().mean() > 0.9
    off = _pixel_agent(augment=False)
    assert all(torch.equal(c, window[:, k]) for k, c in off.crop_window(window, range(5)).items())


def test_window_crops_are_the_shifts_of_the_flattened_window():
    """The same random numbers and pixels as shifting the whole flattened window as one batch,
    for the positions cropped (the others are skipped, not drawn differently)."""
    agent = _pixel_agent()
    window = torch.randint(0, 256, (16, 5, 9, 84, 84), dtype=torch.uint8)
    reference = torch.Generator().set_state(agent.generator.get_state())
    shifts = torch.randint(-4, 5, (16 * 5, 2), generator=reference)
    expected = _gathered_shift(window.flatten(0, 1), shifts).view(16, 5, 9, 84, 84)
    crops = agent.crop_window(window, (0, 1, 3, 4))
    assert sorted(crops) == [0, 1, 3, 4]
    for k, crop in crops.items():
        assert torch.equal(crop, expected[:, k])
    assert torch.equal(agent.generator.get_state(), reference.get_state())
