"""Encoder shapes, FRN + TLU against a direct computation, initialisation."""

import math

import numpy as np
import pytest
import torch
from torch import nn

from pisac_bench.agents.frn import FRN, frn_tlu
from pisac_bench.agents.networks import Actor, ConvEncoder, TwinCritic


def test_encoder_shapes():
    encoder = ConvEncoder(in_channels=9)
    shapes = []
    for layer in encoder.convs:
        if isinstance(layer, FRN):
            layer.register_forward_hook(lambda m, i, o: shapes.append(tuple(o.shape[1:])))
    out = encoder(torch.randint(0, 256, (2, 9, 84, 84), dtype=torch.uint8))
    assert shapes == [(32, 41, 41), (32, 39, 39), (32, 37, 37), (32, 35, 35)]
    assert encoder.linear.in_features == 39200 and encoder.linear.out_features == 50
    assert out.shape == (2, 50)
    # LayerNorm output: per-sample zero mean, unit variance (gamma 1, beta 0 at init).
    torch.testing.assert_close(out.mean(-1), torch.zeros(2), atol=1e-5, rtol=0)


def test_frn_tlu_against_numpy():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2, 3, 4, 5)).astype(np.float32)
    gamma, beta, tau = (rng.normal(size=3).astype(np.float32) for _ in range(3))
    nu2 = (x**2).mean(axis=(2, 3), keepdims=True)
    expected = np.maximum(
        gamma[None, :, None, None] * x / np.sqrt(nu2 + 1e-6) + beta[None, :, None, None],
        tau[None, :, None, None],
    )
    got = frn_tlu(torch.from_numpy(x), *(torch.from_numpy(v) for v in (gamma, beta, tau)))
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-5, atol=1e-6)


def test_frn_initial_parameters():
    frn = FRN(32)
    assert torch.equal(frn.gamma, torch.ones(32))
    assert torch.equal(frn.beta, torch.zeros(32)) and torch.equal(frn.tau, torch.zeros(32))
    assert frn.eps == 1e-6 and not isinstance(frn.eps, nn.Parameter)


def test_glorot_uniform_weights_and_zero_biases():
    modules = [ConvEncoder(9), Actor(50, 6), TwinCritic(50, 6)]
    for module in modules:
        for layer in module.modules():
            if isinstance(layer, (nn.Linear, nn.Conv2d)):
                fan_in = layer.weight[0].numel()
                fan_out = layer.weight.shape[0] * layer.weight[0, 0].numel()
                bound = math.sqrt(6 / (fan_in + fan_out))
                assert layer.weight.abs().max() <= bound
                assert layer.weight.abs().max() > 0.9 * bound  # uniform, not a smaller scale
                assert torch.count_nonzero(layer.bias) == 0
    critic = modules[2]
    assert torch.count_nonzero(critic.q1[-1].bias) == 0


def test_actor_is_unclamped_tanh_gaussian():
    actor = Actor(4, 2)
    features = torch.randn(5, 4)
    action, log_prob = actor.sample(features)
    assert action.shape == (5, 2) and log_prob.shape == (5,)
    assert action.abs().max() <= 1
    torch.testing.assert_close(actor.deterministic(features), torch.tanh(actor(features)[0]))
    with torch.no_grad():
        actor.net[-1].bias[2:] = 30.0  # a huge raw log std is not clamped
    assert actor(features)[1].min() > 20


def test_frn_module_gradients_equal_the_pure_function():
    """The hand-written backward of FRN against autograd through frn_tlu (float64 gradcheck)."""
    from pisac_bench.agents.frn import _FRNTLUFunction

    torch.manual_seed(0)
    x = torch.randn(2, 3, 5, 4, dtype=torch.float64, requires_grad=True)
    params = [torch.randn(3, dtype=torch.float64, requires_grad=True) for _ in range(3)]
    assert torch.autograd.gradcheck(lambda *a: _FRNTLUFunction.apply(*a, 1e-6), (x, *params))
    out_fn = _FRNTLUFunction.apply(x, *params, 1e-6)
    out_ref = frn_tlu(x, *params)
    grad = torch.randn_like(out_ref)
    got = torch.autograd.grad(out_fn, (x, *params), grad)
    expected = torch.autograd.grad(out_ref, (x, *params), grad)
    torch.testing.assert_close(out_fn, out_ref)
    for g, e in zip(got, expected, strict=True):
        torch.testing.assert_close(g, e)


@pytest.mark.slow  # torch.compile builds C++ kernels: about 50 s of one core
def test_compiled_encoder_matches_eager():
    """``compiled=True`` (torch.compile of the input scaling and FRN+TLU) against the eager encoder:
    the same features and gradients in float32; single observations take the eager path."""
    torch.manual_seed(0)
    eager, compiled = ConvEncoder(in_channels=9), ConvEncoder(in_channels=9, compiled=True)
    compiled.load_state_dict(eager.state_dict())
    pixels = torch.randint(0, 256, (4, 9, 84, 84), dtype=torch.uint8)
    outputs, grads = [], []
    for encoder in (eager, compiled):
        out = encoder(pixels)
        out.square().sum().backward()
        outputs.append(out)
        grads.append([p.grad for p in encoder.parameters()])
    torch.testing.assert_close(outputs[1], outputs[0], rtol=1e-4, atol=1e-5)
    for got, expected in zip(grads[1], grads[0], strict=True):
        torch.testing.assert_close(got, expected, rtol=1e-3, atol=1e-4)
    single = pixels[:1]
    assert torch.equal(compiled(single), eager(single))
    with torch.no_grad():  # the no-grad (target encoder) path agrees too
        torch.testing.assert_close(compiled(pixels), eager(pixels), rtol=1e-4, atol=1e-5)


@pytest.mark.slow  # torch.compile builds C++ kernels: about 15 s of one core per dtype
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_compiled_frn_kernels_match_the_eager_ones(dtype):
    """The four FRN kernels through torch.compile against their eager ops, channels_last, with a
    non-zero threshold: the TLU mask must agree (inductor does not round ``tau.to(bf16)`` inside a
    kernel, so the kernels compare against a threshold rounded beforehand)."""
    from pisac_bench.agents.frn import _FRNTLUFunction

    torch.manual_seed(0)
    x = torch.randn(8, 32, 13, 13).to(dtype).contiguous(memory_format=torch.channels_last)
    grad_out = torch.randn_like(x)
    params = [torch.rand(32) + 0.5, torch.randn(32) * 0.1, torch.randn(32) * 0.1]
    results = []
    for compiled in (False, True):
        xs = x.detach().requires_grad_()
        ps = [p.detach().requires_grad_() for p in params]
        out = _FRNTLUFunction.apply(xs, *ps, 1e-6, compiled)
        out.backward(grad_out)
        results.append((out.detach(), xs.grad, *(p.grad for p in ps)))
    (out_e, gx_e, *gp_e), (out_c, gx_c, *gp_c) = results
    assert out_c.dtype == dtype and out_c.is_contiguous(memory_format=torch.channels_last)
    tau = params[2].to(dtype).view(1, -1, 1, 1)
    assert torch.equal(out_c > tau, out_e > tau), "the TLU masks differ"
    tol = {"rtol": 2e-2, "atol": 2e-2} if dtype == torch.bfloat16 else {"rtol": 1e-4, "atol": 1e-5}
    torch.testing.assert_close(out_c.float(), out_e.float(), **tol)
    torch.testing.assert_close(gx_c.float(), gx_e.float(), **tol)
    for got, expected in zip(gp_c, gp_e, strict=True):
        torch.testing.assert_close(got, expected, rtol=1e-3, atol=1e-3)


def test_frn_kernels_run_outside_autocast_and_keep_bf16(monkeypatch):
    """Under bf16 autocast the FRN kernels see autocast off (CUDA's op lists would otherwise run them
    in float32) and return bf16 for a bf16 input, forward and backward."""
    import pisac_bench.agents.frn as frn_module

    seen = []
    for name in ("_eager_frn_forward", "_eager_frn_backward"):
        kernel = getattr(frn_module, name)

        def spy(*args, _kernel=kernel, _name=name):
            seen.append((_name, torch.is_autocast_enabled("cpu")))
            return _kernel(*args)

        monkeypatch.setattr(frn_module, name, spy)
    layer = frn_module.FRN(4)
    x = torch.randn(3, 4, 6, 6, dtype=torch.bfloat16, requires_grad=True)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = layer(x)
        out.float().sum().backward()  # a backward inside autocast too
    assert out.dtype == torch.bfloat16 and x.grad.dtype == torch.bfloat16
    assert seen == [("_eager_frn_forward", False), ("_eager_frn_backward", False)]
