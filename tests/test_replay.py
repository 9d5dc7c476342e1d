"""Replay windows against the stacks the frame-stack wrapper produced."""

import numpy as np
import pytest
import torch

from pisac_bench.replay import ReplayBuffer, stacks_from_frames
from pisac_bench.wrappers import FrameStack, make_env
from tests.wrappers.test_gymnasium import CountingEnv


def _record(env, buf, episodes, seed, partial_last=0):
    """Run a random policy; return per absolute slot (episode, t) and per episode the obs/actions."""
    rng = np.random.default_rng(seed)
    slots, record = [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        buf.add_reset(obs)
        ep = {"obs": [obs], "actions": [], "rewards": [], "terminated": []}
        slots.append((e, 0))
        done, t = False, 0
        while not done:
            action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            obs, reward, terminated, truncated, _ = env.step(action)
            buf.add_step(action, reward, terminated, obs)
            t += 1
            slots.append((e, t))
            for key, value in zip(
                ("obs", "actions", "rewards", "terminated"),
                (obs, action, reward, terminated),
                strict=True,
            ):
                ep[key].append(value)
            done = terminated or truncated or (e == episodes - 1 and partial_last and t == partial_last)
        record.append(ep)
    return slots, record


def _check_all_windows(buf, slots, record, window):
    oldest = buf.num_added - len(buf)
    starts = buf.valid_window_starts(window)
    expected_starts = []
    for absolute in range(oldest, buf.num_added):
        e, t = slots[absolute]
        ep = record[e]
        episode_first = absolute - t
        inside = t + window - 1 <= len(ep["actions"])
        history_kept = max(absolute - (buf.frame_stack - 1), episode_first) >= oldest
        if inside and history_kept:
            expected_starts.append(absolute)
    assert starts.tolist() == expected_starts
    frames, actions, rewards, discounts = buf.gather(starts, window)
    batch = buf.to_batch((frames, actions, rewards, discounts))
    for i, absolute in enumerate(starts.tolist()):
        e, t = slots[absolute]
        ep = record[e]
        expected_obs = np.stack(ep["obs"][t : t + window])
        np.testing.assert_array_equal(batch.obs[i].numpy(), expected_obs)
        np.testing.assert_array_equal(
            batch.actions[i].numpy(), np.stack(ep["actions"][t : t + window - 1])
        )
        np.testing.assert_allclose(
            batch.rewards[i].numpy(), ep["rewards"][t : t + window - 1], rtol=1e-6
        )
        np.testing.assert_array_equal(
            batch.discounts[i].numpy(), 1.0 - np.array(ep["terminated"][t : t + window - 1])
        )
    return starts


def test_windows_equal_wrapped_env_stacks_across_episodes_and_ring_wrap():
    # Off-protocol action repeat 8 makes 125-agent-step episodes, so a few hundred renders cover
    # three episodes, and a 200-slot ring wraps.
    env = make_env("cartpole-swingup", seed=0, action_repeat=8)
    buf = ReplayBuffer((3, 84, 84), np.uint8, 1, capacity=200, frame_stack=3, seed=0)
    slots, record = _record(env, buf, episodes=3, seed=10, partial_last=40)
    assert buf.num_added == 126 * 2 + 41 > buf.capacity
    for window in (2, 5):
        starts = _check_all_windows(buf, slots, record, window)
        steps_in = [slots[s][1] for s in starts]
        assert 0 in steps_in, "windows at an episode start are sampled"
        assert 125 - window + 1 in steps_in, "the last window of an episode is sampled"
    batch = buf.sample(64, 5)
    assert batch.obs.shape == (64, 5, 9, 84, 84) and batch.obs.dtype == torch.uint8


def test_fake_env_many_episodes_and_wraps():
    """A fast check over many ring wraps with the real FrameStack over a counting env."""
    env = FrameStack(CountingEnv(length=7), 3)
    buf = ReplayBuffer((1, 2, 2), np.float32, 1, capacity=23, frame_stack=3, seed=0)
    slots, record = [], []
    for round_ in range(6):
        s, r = _record(env, buf, episodes=2, seed=round_)
        offset = len(record)
        slots += [(e + offset, t) for e, t in s]
        record += r
        for window in (2, 3, 5):
            _check_all_windows(buf, slots, record, window)


def test_no_window_crosses_an_episode_boundary():
    buf = ReplayBuffer((1,), np.float32, 1, capacity=1000, frame_stack=1, seed=0)
    for episode in range(50):
        buf.add_reset(np.array([1000.0 * episode]))
        for t in range(1, 5):
            buf.add_step(np.zeros(1), 1.0, False, np.array([1000.0 * episode + t]))
    batch = buf.sample(4096, 5)
    obs = batch.obs[..., 0]
    assert torch.equal(obs // 1000, (obs[:, :1] // 1000).expand_as(obs))
    assert torch.equal(obs[:, 1:] - obs[:, :-1], torch.ones(4096, 4))
    assert set((obs[:, 0] % 1000).tolist()) == {0.0}  # a 4-step episode has one 5-step window
    with pytest.raises(ValueError, match="no \\(or too few\\) windows of 6"):
        buf.sample(1, 6)


def test_terminated_discount_and_errors():
    buf = ReplayBuffer((2,), np.float32, 1, capacity=10)
    with pytest.raises(RuntimeError, match="add_reset"):
        buf.add_step(np.zeros(1), 0.0, False, np.zeros(2))
    buf.add_reset(np.zeros(2))
    with pytest.raises(ValueError, match="expected \\(2,\\)"):
        buf.add_step(np.zeros(1), 0.0, False, np.zeros(3))
    buf.add_step(np.zeros(1), 1.0, True, np.ones(2))
    batch = buf.sample(3, 2)
    assert batch.discounts.tolist() == [[0.0]] * 3


def test_stacks_from_frames():
    frames = torch.arange(2 * 4 * 1 * 1 * 1).view(2, 4, 1, 1, 1)
    stacks = stacks_from_frames(frames, 3)
    assert stacks.shape == (2, 2, 3, 1, 1)
    assert stacks[0, :, :, 0, 0].tolist() == [[0, 1, 2], [1, 2, 3]]


def test_memory_per_slot_at_capacity(tmp_path):
    buf = ReplayBuffer((3, 84, 84), np.uint8, 6, capacity=100_000, frame_stack=3)
    assert buf.nbytes_per_slot() <= 1.05 * 21_168
    mapped = ReplayBuffer(
        (3, 84, 84), np.uint8, 1, capacity=50, frame_stack=3, memmap_path=tmp_path / "f.npy"
    )
    mapped.add_reset(np.full((9, 84, 84), 7, np.uint8))
    assert np.load(tmp_path / "f.npy", mmap_mode="r")[0].max() == 7


@pytest.mark.parametrize("episodes", [2, 9])  # 9 episodes of 9 slots wrap a 40-slot ring
def test_checkpoint_keeps_only_the_written_slots(episodes):
    """A buffer restored from ``stored_frames`` (or, for older checkpoints, the whole store) samples
    exactly what the original samples; a frame array of another length is refused."""
    env = FrameStack(CountingEnv(length=8), 3)
    original = ReplayBuffer((1, 2, 2), np.float32, 1, 40, frame_stack=3, seed=5)
    _record(env, original, episodes, seed=0)
    written = min(original.num_added, 40)
    assert original.num_added == 9 * episodes
    assert original.stored_frames.shape == (written, 1, 2, 2)
    state = original.state_arrays()
    for frames in (original.stored_frames.copy(), original.frames.copy()):
        restored = ReplayBuffer((1, 2, 2), np.float32, 1, 40, frame_stack=3, seed=99)
        restored.load_state(state, frames)
        expected, got = original.sample(6, 3), restored.sample(6, 3)
        for a, b in zip(expected, got, strict=True):
            np.testing.assert_array_equal(a.numpy(), b.numpy())
        original.load_state(state, original.frames.copy())  # rewind the sampler for the next pass
    with pytest.raises(ValueError, match="checkpoint frames are"):
        ReplayBuffer((1, 2, 2), np.float32, 1, 40, frame_stack=3).load_state(state, frames[:3])
