"""The code-geometry diagnostics against torch.distributions, brute force and the CEB residual."""

import pytest
import torch
from torch.distributions import MultivariateNormal, kl_divergence

import pisac_bench.agents.pisac as pisac_module
from pisac_bench.agents import metrics_to_floats
from pisac_bench.agents.latent_geometry import code_rms, nearest_other_kl, unit_gaussian_kl
from pisac_bench.agents.losses import ceb_residual
from tests.fakes import random_pixel_batch, small_pisac

B = 16


def _gaussians(means):
    return MultivariateNormal(means, covariance_matrix=torch.eye(means.shape[-1]))


def test_kl_is_torch_distributions_kl_of_unit_gaussians():
    g = torch.Generator().manual_seed(0)
    p, q = torch.randn(7, 5, generator=g) * 3, torch.randn(7, 5, generator=g)
    expected = kl_divergence(_gaussians(p), _gaussians(q))
    torch.testing.assert_close(unit_gaussian_kl(p, q), expected, rtol=1e-5, atol=1e-5)


def test_kl_refuses_unequal_shapes():
    with pytest.raises(ValueError, match="shapes must agree"):
        unit_gaussian_kl(torch.zeros(3, 2), torch.zeros(3, 4))


def test_nearest_other_kl_is_the_brute_force_minimum():
    g = torch.Generator().manual_seed(1)
    means = torch.randn(9, 4, generator=g)
    expected = [
        min(0.5 * float(((means[i] - means[j]) ** 2).sum()) for j in range(9) if j != i)
        for i in range(9)
    ]
    torch.testing.assert_close(nearest_other_kl(means), torch.tensor(expected), rtol=1e-6, atol=1e-6)


def test_nearest_other_kl_sees_duplicates_and_needs_two_rows():
    # Two equal codes are at KL 0 from each other; a row is never its own neighbour.
    means = torch.tensor([[1.0, 2.0], [1.0, 2.0], [4.0, 6.0]])
    torch.testing.assert_close(nearest_other_kl(means), torch.tensor([0.0, 0.0, 12.5]))
    with pytest.raises(ValueError, match="K >= 2"):
        nearest_other_kl(torch.zeros(1, 3))


def test_code_rms_by_hand():
    # sqrt((1 + 4 + 9 + 16) / 4)
    torch.testing.assert_close(
        code_rms(torch.tensor([[1.0, -2.0], [3.0, 4.0]])), torch.tensor(30 / 4) ** 0.5
    )


def test_the_logged_residual_estimates_the_kl_from_e_to_b():
    # z = forward mean + unit noise; the residual's mean over the noise is KL(e || b).
    g = torch.Generator().manual_seed(2)
    forward, backward = torch.randn(4, 50, generator=g), torch.randn(4, 50, generator=g)
    draws = 20000
    z = forward.repeat(draws, 1) + torch.randn(draws * 4, 50, generator=g)
    residual = ceb_residual(z, forward.repeat(draws, 1), backward.repeat(draws, 1)).view(draws, 4)
    kl = unit_gaussian_kl(forward, backward)
    # The residual's per-draw std is |forward - backward| = sqrt(2 KL): 4 standard errors.
    tolerance = 4 * (2 * kl).sqrt() / draws**0.5
    assert torch.all((residual.mean(0) - kl).abs() < tolerance), (residual.mean(0), kl)


def _agent(**kwargs):
    return small_pisac(B, **kwargs)


@pytest.fixture(scope="module")
def batch():
    return random_pixel_batch(B, 5, seed=0)


def test_an_update_logs_the_geometry_and_trains_as_without_it(batch, monkeypatch):
    with_geometry = _agent()
    logged = metrics_to_floats(with_geometry.update(batch))
    assert logged["ceb/z_mean_rms"] > 0
    assert logged["ceb/KL_b_y0_nearest_other_nats"] > 0
    assert logged["ceb/KL_b_y0_b_y1_nats"] >= 0

    monkeypatch.setattr(pisac_module, "_code_geometry", lambda *means: {})
    without = _agent()
    plain = metrics_to_floats(without.update(batch))
    # The diagnostics draw no random numbers and touch no tensor the update uses: the same
    # weights, the same generator state and bit-for-bit the same other metrics.
    assert set(logged) - set(plain) == {
        "ceb/z_mean_rms",
        "ceb/KL_b_y0_nearest_other_nats",
        "ceb/KL_b_y0_b_y1_nats",
    }
    assert {k: logged[k] for k in plain} == plain
    for name, module in with_geometry._modules().items():
        other = without._modules()[name]
        for (key, a), (_, b) in zip(
            module.state_dict().items(), other.state_dict().items(), strict=True
        ):
            assert torch.equal(a, b), f"{name}.{key}"
    assert torch.equal(with_geometry.generator.get_state(), without.generator.get_state())


def test_mvsp_has_no_y1_geometry(batch):
    logged = metrics_to_floats(_agent(mvsp=True).update(batch))
    assert "ceb/KL_b_y0_b_y1_nats" not in logged
    assert "ceb/KL_b_y0_nearest_other_nats" in logged
