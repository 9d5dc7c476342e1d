"""Where each loss's gradients go, after real updates of PI-SAC on pixel batches."""

import copy

import numpy as np
import pytest
import torch

from pisac_bench.agents import metrics_to_floats
from tests.fakes import random_pixel_batch, small_pisac

B = 16


def _params(module):
    return [p.detach().clone() for p in module.parameters()]


def _same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def _lerped(old, online, tau):
    return [o + tau * (n - o) for o, n in zip(old, online, strict=True)]


def _assert_close_list(got, expected):
    for g, e in zip(got, expected, strict=True):
        torch.testing.assert_close(g, e, rtol=0, atol=1e-7)


@pytest.fixture(scope="module")
def batch():
    return random_pixel_batch(B, 5, seed=0)


def _agent(**kwargs):
    return small_pisac(B, **kwargs)


def test_actor_loss_changes_no_encoder_weight(batch):
    agent = _agent()
    encoder, actor = _params(agent.encoder), _params(agent.sac.actor)
    agent.encoder.zero_grad(set_to_none=True)
    features = agent.encoder(batch.obs[:, 0])
    agent.sac.actor_and_alpha_step(features, agent.generator)
    assert _same(_params(agent.encoder), encoder)
    assert all(p.grad is None for p in agent.encoder.parameters())
    assert not _same(_params(agent.sac.actor), actor)


def test_sac_step_routing_and_target_updates(batch):
    agent = _agent()
    window = agent.prepare_window(batch.obs)
    enc0, tenc0 = _params(agent.encoder), _params(agent.target_encoder)
    tcritic0 = _params(agent.sac.target_critic)
    benc0 = _params(agent.backward_encoder)
    agent.sac_step(window, batch)
    enc1 = _params(agent.encoder)
    assert not _same(enc1, enc0), "the critic loss trains the encoder"
    _assert_close_list(_params(agent.target_encoder), _lerped(tenc0, enc1, 0.005))
    _assert_close_list(
        _params(agent.sac.target_critic), _lerped(tcritic0, _params(agent.sac.critic), 0.005)
    )
    assert _same(_params(agent.backward_encoder), benc0)

    tenc1, tcritic1 = _params(agent.target_encoder), _params(agent.sac.target_critic)
    heads0 = _params(agent.forward_head) + _params(agent.backward_head)
    agent.ceb_step(window, batch)
    enc2 = _params(agent.encoder)
    assert not _same(enc2, enc1), "the CEB loss trains the encoder"
    assert not _same(_params(agent.forward_head) + _params(agent.backward_head), heads0)
    _assert_close_list(_params(agent.backward_encoder), _lerped(benc0, enc2, 0.05))
    assert all(not p.requires_grad for p in agent.backward_encoder.parameters())
    assert _same(_params(agent.target_encoder), tenc1)
    assert _same(_params(agent.sac.target_critic), tcritic1)


def test_update_is_sac_step_then_ceb_step_on_one_batch(batch):
    a, b = _agent(), _agent()
    metrics = a.update(batch)
    window = b.prepare_window(batch.obs)
    b.sac_step(window, batch)
    b.ceb_step(window, batch)
    for name, module in a._modules().items():
        assert _same(_params(module), _params(b._modules()[name])), name
    for key in ("loss/critic", "loss/actor", "loss/ceb", "ceb/I_YZ_y0_nats", "ceb/I_XZ_given_Y_y1_nats"):
        assert torch.isfinite(torch.as_tensor(metrics[key]))


def test_pretraining_freezes_the_sac_targets(batch):
    agent = _agent()
    tenc0, tcritic0 = _params(agent.target_encoder), _params(agent.sac.target_critic)
    critic0, actor0 = _params(agent.sac.critic), _params(agent.sac.actor)
    benc0, enc0 = _params(agent.backward_encoder), _params(agent.encoder)
    agent.pretrain_update(batch)
    assert _same(_params(agent.target_encoder), tenc0)
    assert _same(_params(agent.sac.target_critic), tcritic0)
    assert _same(_params(agent.sac.critic), critic0) and _same(_params(agent.sac.actor), actor0)
    enc1 = _params(agent.encoder)
    assert not _same(enc1, enc0)
    _assert_close_list(_params(agent.backward_encoder), _lerped(benc0, enc1, 0.05))


@pytest.mark.parametrize(
    "switches",
    [
        {"augment": False},
        {"beta": 0.0},
        {"action_conditioning": False},
        {"backward_rewards": False},
        {"smoothing_weight": 0.0},
        {"mvsp": True},
        {"mvsp": True, "mvsp_future_rewards": False},
        {"generative": True},
    ],
)
def test_ablation_switches_run(batch, switches):
    agent = _agent(**switches)
    metrics = {k: float(v) for k, v in agent.update(batch).items()}
    assert all(np.isfinite(list(metrics.values())))
    if switches.get("generative"):
        assert "ceb/prediction_loss_y0" in metrics and "ceb/I_YZ_y0_nats" not in metrics
    if switches.get("mvsp"):
        assert "ceb/I_XZ_given_Y_y1_nats" not in metrics
        # The paper's main MVSP keeps the actions and future rewards; the appendix's has neither.
        keeps = switches.get("mvsp_future_rewards", True)
        assert agent.forward_head.conditioning_dim == (6 if keeps else 0)
        assert agent.backward_head.conditioning_dim == (3 if keeps else 0)
    if "action_conditioning" in switches:
        assert agent.forward_head.conditioning_dim == 0


def test_beta_zero_removes_the_residual_from_the_loss(batch):
    agent = _agent(beta=0.0, smoothing_weight=0.6)
    metrics = agent.pretrain_update(batch)
    torch.testing.assert_close(metrics["loss/ceb"], -metrics["ceb/I_YZ_y0_nats"])


def test_state_dict_round_trip(batch):
    a = _agent()
    a.update(batch)
    b = _agent()
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    ma, mb = a.update(batch), b.update(batch)
    for key in ma:
        torch.testing.assert_close(ma[key], mb[key], rtol=0, atol=0)


@pytest.mark.parametrize(
    ("options", "atol"),
    [
        # Fused kernels: float32 rounding only. Compiling takes half a minute: slow marker.
        pytest.param({"compile_encoder": True}, 1e-4, marks=pytest.mark.slow),
        ({"bf16": True, "channels_last": True}, 5e-2),  # the measured bf16 tolerance
        pytest.param(
            {"bf16": True, "channels_last": True, "compile_encoder": True}, 5e-2, marks=pytest.mark.slow
        ),
    ],
)
def test_speed_options_keep_the_first_update(batch, options, atol):
    """The speed options (bf16, channels_last, compiled FRN) give the fp32 eager agent's first
    update: the same losses and CEB bounds within the tolerance of their arithmetic."""
    expected = metrics_to_floats(_agent().update(batch))
    got = metrics_to_floats(_agent(**options).update(batch))
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        assert abs(got[key] - value) <= atol * max(1.0, abs(value)), (key, got[key], value)


def test_actor_step_sees_the_features_from_before_the_critic_update(batch, monkeypatch):
    """As the released ``train_pix``: the actor and temperature steps use the x0 features computed
    for the critic step (before the critic's update changed the encoder), detached."""
    agent = _agent()
    window = agent.prepare_window(batch.obs)
    with torch.no_grad():
        before = agent.encode_units(agent.encoder, window.units[0])
    seen = []
    step = agent.sac.actor_and_alpha_step
    monkeypatch.setattr(
        agent.sac,
        "actor_and_alpha_step",
        lambda f, g, **kw: seen.append(f.detach().clone()) or step(f, g, **kw),
    )
    agent.sac_step(window, batch)
    with torch.no_grad():
        after = agent.encode_units(agent.encoder, window.units[0])
    assert torch.equal(seen[0], before)
    assert not torch.equal(seen[0], after), "the critic step changed the encoder"


def test_the_ceb_heads_batch_norm_epsilon_is_the_released_one():
    agent = _agent()
    assert agent.forward_head.norm.eps == 1e-3 and agent.backward_head.norm.eps == 1e-3
    # With epsilon 1e-3 an untrained head's tiny across-batch spread stays tiny (std << 1).
    features = torch.randn(256, 50) * 1e-3 + torch.randn(50)
    z = agent.backward_head(features, torch.zeros(256, 3))
    assert z.std(0).mean() < 0.2
