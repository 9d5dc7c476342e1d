"""The loss functions against values computed by hand."""

import copy
import math

import pytest
import torch
from torch import nn

from pisac_bench.agents.losses import (
    actor_loss,
    catgen,
    ceb_loss,
    ceb_residual,
    critic_loss,
    ema_update_,
    sac_critic_target,
    temperature_loss,
    unit_gaussian_log_prob,
)
from pisac_bench.agents.networks import squashed_gaussian_log_prob

T = torch.tensor


def test_critic_target_bootstraps_through_truncation():
    # Sample 0 a mid-episode step, sample 1 a time-limit truncation (discount stays 1),
    # sample 2 a termination (discount 0).
    target = sac_critic_target(
        rewards=T([1.0, 0.5, 2.0]),
        discounts=T([1.0, 1.0, 0.0]),
        next_q1=T([2.0, 3.0, 7.0]),
        next_q2=T([1.5, 4.0, 9.0]),
        next_log_prob=T([0.1, -0.2, 0.3]),
        alpha=0.5,
        gamma=0.9,
    )
    # 1 + 0.9 * (1.5 - 0.05); 0.5 + 0.9 * (3 + 0.1); 2 + 0
    torch.testing.assert_close(target, T([2.305, 3.29, 2.0]))
    assert not target.requires_grad


def test_critic_loss():
    q1 = T([1.0, 2.0], requires_grad=True)
    q2 = T([0.0, 2.0], requires_grad=True)
    loss = critic_loss(q1, q2, T([1.0, 1.0]))
    torch.testing.assert_close(loss, T(0.75))  # 0.5 * (0.5 + 1.0)
    loss.backward()
    torch.testing.assert_close(q1.grad, T([0.0, 0.5]))  # 0.5 * 2 * (q - y) / 2


def test_actor_loss_uses_min_q_and_detached_alpha():
    alpha = T(0.2, requires_grad=True)
    loss = actor_loss(T([0.5, -0.5]), T([1.0, 2.0]), T([2.0, 1.0]), alpha)
    torch.testing.assert_close(loss, T(-1.0))  # mean(0.1 - 1, -0.1 - 1)
    assert not loss.requires_grad


def test_temperature_loss_and_its_gradient():
    log_alpha = T(0.5, requires_grad=True)
    log_prob = T([1.0, -1.0], requires_grad=True)
    loss = temperature_loss(log_alpha, log_prob, target_entropy=-1.0)
    torch.testing.assert_close(loss, T(0.5))  # mean(0.5 * 0, 0.5 * 2)
    loss.backward()
    torch.testing.assert_close(log_alpha.grad, T(1.0))
    assert log_prob.grad is None


def test_ema_update():
    target, online = nn.Linear(2, 1), nn.Linear(2, 1)
    nn.init.zeros_(target.weight), nn.init.zeros_(target.bias)
    nn.init.ones_(online.weight), nn.init.constant_(online.bias, -2.0)
    ema_update_(target, online, 0.005)
    torch.testing.assert_close(target.weight, torch.full((1, 2), 0.005))
    torch.testing.assert_close(target.bias, T([-0.01]))


def test_unit_gaussian_log_prob():
    value = unit_gaussian_log_prob(T([[1.0, 0.0]]), T([[0.0, 0.0]]))
    torch.testing.assert_close(value, T([-0.5 - math.log(2 * math.pi)]))


def test_ceb_residual():
    # log e = -c (z at the forward mean); log b = -0.5 * (1 + 4) - c.
    value = ceb_residual(T([[1.0, 0.0]]), T([[1.0, 0.0]]), T([[0.0, 2.0]]))
    torch.testing.assert_close(value, T([2.5]))


def test_catgen_log_softmax_with_log_k_offset():
    z = T([[0.0], [1.0]])
    backward = T([[0.0], [2.0]])
    # Row 0: logits (0, -2) -> log softmax at 0 = -log(1 + e^-2). Row 1: logits (-0.5, -0.5).
    expected = T([math.log(2) - math.log(1 + math.exp(-2)), 0.0])
    torch.testing.assert_close(catgen(z, backward), expected)


def test_catgen_is_at_most_log_k():
    z = torch.randn(256, 50) * 10
    values = catgen(z, z.clone())
    assert values.max() <= math.log(256) + 1e-5
    assert values.mean() > math.log(256) - 0.01  # well separated: the bound is reached


def test_ceb_loss_with_forward_smoothing():
    loss = ceb_loss(T([1.0, 2.0]), T([0.5, 0.5]), T([3.0, 1.0]), beta=0.1, smoothing_weight=0.6)
    # (0.1 - 0.5 + 0.06 * 3, 0.2 - 0.5 + 0.06 * 1) = (-0.22, -0.24)
    torch.testing.assert_close(loss, T(-0.23))
    paper = ceb_loss(T([1.0, 2.0]), T([0.5, 0.5]), T([3.0, 1.0]), beta=0.1, smoothing_weight=0.0)
    torch.testing.assert_close(paper, T(-0.35))


def test_squashed_gaussian_log_prob_matches_torch_distributions():
    mean, log_std = T([[0.3, -1.0]]), T([[-0.5, 0.2]])
    pre_tanh = T([[0.7, -2.5]])
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mean, log_std.exp()), [torch.distributions.TanhTransform()]
    )
    expected = dist.log_prob(torch.tanh(pre_tanh)).sum(-1)
    torch.testing.assert_close(squashed_gaussian_log_prob(pre_tanh, mean, log_std), expected)


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match="shapes must agree"):
        critic_loss(T([1.0]), T([1.0, 2.0]), T([1.0]))
    with pytest.raises(ValueError, match="shapes must agree"):
        catgen(torch.zeros(4, 3), torch.zeros(4, 2))


def test_generative_prediction_loss_by_hand():
    """sum over H, W of the mean over channels of the pixel squared error, plus the mean over the
    rewards of their squared error (the released Keras mean_squared_error, summed over H, W)."""
    from pisac_bench.agents.losses import generative_prediction_loss

    pixels = torch.tensor([[[[0.5, 1.0]], [[0.0, 0.25]]]])  # (1, C=2, H=1, W=2)
    target = torch.tensor([[[[0.0, 1.0]], [[1.0, 0.75]]]])
    # per pixel mean over C: (0.25 + 1) / 2 = 0.625 and (0 + 0.25) / 2 = 0.125; sum 0.75
    rewards, target_rewards = torch.tensor([[1.0, 2.0, 4.0]]), torch.tensor([[0.0, 0.0, 1.0]])
    # (1 + 4 + 9) / 3 = 14 / 3
    got = generative_prediction_loss(pixels, target, rewards, target_rewards)
    torch.testing.assert_close(got, torch.tensor([0.75 + 14.0 / 3.0]))


def test_the_generative_decoders_are_the_released_ones():
    from torch import nn

    from pisac_bench.agents.ceb import Decoder

    decoder = Decoder(z_dim=50, out_channels=9, reward_dim=3)
    assert decoder.proj.out_features == 64  # an 8x8 projection
    deconvs = [m for m in decoder.deconvs if isinstance(m, nn.ConvTranspose2d)]
    assert [m.out_channels for m in deconvs] == [128, 64, 32, 9]
    assert [m.kernel_size[0] for m in deconvs] == [3, 3, 11, 3]
    assert [m.stride[0] for m in deconvs] == [2, 2, 1, 2]
    relus = [i for i, m in enumerate(decoder.deconvs) if isinstance(m, nn.ReLU)]
    assert relus == [1, 3]  # after the first two transposed convolutions only
    shapes = []
    h = decoder.proj(torch.zeros(2, 50)).view(2, 1, 8, 8)
    for m in decoder.deconvs:
        h = m(h)
        if isinstance(m, nn.ConvTranspose2d):
            shapes.append(tuple(h.shape[2:]))
    assert shapes == [(16, 16), (32, 32), (42, 42), (84, 84)]
    pixels, rewards = decoder(torch.randn(4, 50) * 10)
    assert pixels.min() >= 0 and pixels.max() <= 1 and rewards.shape == (4, 3)
    assert [m.out_features for m in decoder.reward if isinstance(m, nn.Linear)] == [50, 25, 3]


def test_foreach_ema_equals_a_lerp_per_tensor_bit_for_bit():
    """The fused ``_foreach_lerp_`` EMA against the per-tensor ``lerp_`` it replaced."""
    torch.manual_seed(0)
    online = nn.Sequential(nn.Linear(50, 64), nn.LayerNorm(64), nn.Linear(64, 3))
    target, reference = nn.Sequential(*[copy.deepcopy(m) for m in online]), copy.deepcopy(online)
    reference.load_state_dict(target.state_dict())
    with torch.no_grad():
        for p in online.parameters():
            p.add_(torch.randn_like(p))
    ema_update_(target, online, 0.005)
    with torch.no_grad():
        for p_ref, p_online in zip(reference.parameters(), online.parameters(), strict=True):
            p_ref.lerp_(p_online, 0.005)
    for got, expected in zip(target.parameters(), reference.parameters(), strict=True):
        assert torch.equal(got, expected)
