"""Representation PI-SAC: who takes z_e^det, where each loss's gradients go, and the frozen variant."""

import numpy as np
import pytest
import torch
from gymnasium import spaces

from pisac_bench.agents import make_agent
from pisac_bench.agents.ceb import CEBHead
from tests.fakes import random_pixel_batch

B = 16
VARIANTS = ["pisac-rep-actor", "pisac-rep-critic", "pisac-rep-both", "pisac-rep-critic-grads"]


@pytest.fixture(scope="module")
def batch():
    return random_pixel_batch(B, 5, seed=1)


def _agent(name, **options):
    return make_agent(
        name,
        spaces.Box(0, 255, (9, 84, 84), np.uint8),
        spaces.Box(-1, 1, (2,), np.float32),
        device="cpu",
        batch_size=B,
        **options,
    )


def _snapshot(agent):
    return {
        name: [p.detach().clone() for p in module.parameters()]
        for name, module in agent._modules().items()
    }


def _changed(before, after):
    return {
        name
        for name in before
        if not all(torch.equal(x, y) for x, y in zip(before[name], after[name], strict=True))
    }


# What the SAC step alone changes in each variant, besides the critics, actor and temperature
# ("sac") and the soft targets. Only critic_encoder_grads lets a SAC loss reach the encoder.
SAC_STEP_CHANGES = {
    "pisac-rep-actor": set(),
    "pisac-rep-critic": set(),
    "pisac-rep-both": set(),
    "pisac-rep-critic-grads": {"encoder", "forward_head"},
}


@pytest.mark.parametrize("name", VARIANTS)
def test_the_sac_losses_reach_the_encoder_only_with_critic_encoder_grads(batch, name):
    agent = _agent(name)
    window = agent.prepare_window(batch.obs)
    before = _snapshot(agent)
    agent.sac_step(window, batch)
    changed = _changed(before, _snapshot(agent))
    targets = {"target_encoder"} if "encoder" in changed else set()
    targets |= {"target_critic_head"} if "forward_head" in changed else set()
    assert changed == {"sac"} | SAC_STEP_CHANGES[name] | targets
    if not name.endswith("grads"):
        # No SAC loss leaves a gradient on the encoder or a head (none is even computed).
        for module in ("encoder", "forward_head", "critic_forward_head"):
            if module in agent._modules():
                params = agent._modules()[module].parameters()
                assert all(p.grad is None for p in params), module


@pytest.mark.parametrize("name", VARIANTS)
def test_the_ceb_step_trains_the_encoder_and_every_objectives_heads(batch, name):
    agent = _agent(name)
    window = agent.prepare_window(batch.obs)
    before = _snapshot(agent)
    metrics = agent.ceb_step(window, batch)
    changed = _changed(before, _snapshot(agent))
    heads = {"forward_head", "backward_head"}
    if name == "pisac-rep-both":
        heads |= {"critic_forward_head", "critic_backward_head"}
        assert {"loss/ceb", "loss/ceb_critic", "ceb_critic/I_YZ_y0_nats"} <= set(metrics)
    assert changed == {"encoder", "backward_encoder"} | heads
    assert all(torch.isfinite(torch.as_tensor(v)) for v in metrics.values())


def test_both_gives_actor_and_critic_their_own_objective(batch):
    agent = _agent("pisac-rep-both")
    assert agent.actor_head is agent.forward_head
    assert agent.critic_head is agent.critic_objective.forward_head
    assert agent.critic_head is not agent.actor_head
    assert [o.name for o in agent.ceb_objectives()] == ["ceb", "ceb_critic"]


@pytest.mark.parametrize(
    ("name", "actor_dim", "critic_dim"),
    [
        ("pisac-rep-actor", "z", "features"),
        ("pisac-rep-critic", "features", "z"),
        ("pisac-rep-both", "z", "z"),
        ("pisac-rep-critic-grads", "features", "z"),
    ],
)
def test_the_networks_take_z_or_the_conv_features(batch, name, actor_dim, critic_dim):
    # z_dim 40 and feature_dim 50 tell the two inputs apart by size.
    agent = _agent(name, z_dim=40)
    size = {"z": 40, "features": 50}
    assert agent.sac.actor.net[0].in_features == size[actor_dim]
    assert agent.sac.critic.q1[0].in_features == size[critic_dim] + 2
    agent.update(batch)


def test_acting_uses_z_e_det_with_running_statistics(batch):
    agent = _agent("pisac-rep-actor")
    for _ in range(3):
        agent.update(batch)
    obs = batch.obs[0, 0]
    head = agent.forward_head
    with torch.no_grad():
        features = agent.encode(agent.encoder, obs.unsqueeze(0))
        pre = head.net(features)
        norm = head.norm
        z = (pre - norm.running_mean) / torch.sqrt(norm.running_var + norm.eps) * norm.weight + norm.bias
        expected = agent.sac.actor.deterministic(z)[0].numpy()
    assert norm.num_batches_tracked.item() == 3, "the running statistics follow the CEB steps"
    np.testing.assert_allclose(agent.act(obs.numpy(), explore=False), expected, rtol=0, atol=1e-6)


def test_representation_needs_running_stats_and_no_conditioning():
    with pytest.raises(ValueError, match="running_stats"):
        CEBHead(50, 0).representation(torch.zeros(2, 50))
    with pytest.raises(ValueError, match="running_stats"):
        CEBHead(50, 6, running_stats=True).representation(torch.zeros(2, 50))


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"representation": "decoder"}, "must be one of actor, critic, both"),
        ({"action_conditioning": True}, "no future actions"),
        ({"generative": True}, "contrastive"),
    ],
)
def test_bad_variant_options_are_refused(options, message):
    with pytest.raises(ValueError, match=message):
        _agent("pisac-rep-both", **options)


def test_a_frozen_representation_never_changes(batch):
    source = _agent("pisac-rep-both")
    source.update(batch)
    agent = _agent("pisac-rep-both", frozen_representation=True)
    loaded = agent.load_representation(source.state_dict())
    assert loaded == [
        "encoder",
        "target_encoder",
        "forward_head",
        "critic_forward_head",
        "target_critic_head",
    ]
    frozen = {name: m for name, m in agent._modules().items() if name in loaded}
    before = {n: [t.clone() for t in m.state_dict().values()] for n, m in frozen.items()}
    sac_before = _snapshot(agent)["sac"]
    for _ in range(3):
        agent.update(batch)
    for name, module in frozen.items():
        assert all(
            torch.equal(x, y) for x, y in zip(before[name], module.state_dict().values(), strict=True)
        ), name
    assert torch.equal(
        agent.encoder.state_dict()["convs.0.weight"], source.encoder.state_dict()["convs.0.weight"]
    )
    assert _changed({"sac": sac_before}, _snapshot(agent)) == {"sac"}
    assert agent.pretrain_updates(None) == 0


def test_a_one_head_source_gives_both_networks_its_representation(batch):
    source = _agent("pisac-rep-actor")
    source.update(batch)
    agent = _agent("pisac-rep-both", frozen_representation=True)
    agent.load_representation(source.state_dict())
    for head in (agent.forward_head, agent.critic_head, agent.target_critic_head):
        for key, value in source.forward_head.state_dict().items():
            assert torch.equal(head.state_dict()[key], value)


def test_a_representation_of_other_sizes_is_refused_before_anything_is_copied(batch):
    source = _agent("pisac-rep-both", z_dim=40)
    agent = _agent("pisac-rep-both", frozen_representation=True)
    before = [t.clone() for t in agent.encoder.state_dict().values()]
    with pytest.raises(
        ValueError, match=r"forward_head\.net\.4\.weight: source \(40, 128\), here \(50, 128\)"
    ):
        agent.load_representation(source.state_dict())
    assert all(
        torch.equal(x, y) for x, y in zip(before, agent.encoder.state_dict().values(), strict=True)
    )
    with pytest.raises(ValueError, match="the source has no 'forward_head'"):
        agent.load_representation({"encoder": source.encoder.state_dict()})
