"""The device audit on this CPU: each GPU cost named at its line, and the reference agents' updates
free of them.

The oracle for the audit is the marked lines of ``_costly_update``: every line that a GPU would pay
for carries ``# expect: KIND``, and the audit must name exactly those lines with those kinds, no
others (the unmarked lines are the device-clean ways to write the same things).
"""

import inspect
import re
import warnings

import numpy as np
import pytest
import torch
from gymnasium import spaces

from pisac_bench.agents.device_audit import (
    DATA_DEPENDENT,
    DEFAULT_DEVICE,
    HOST_READ,
    DeviceAudit,
    audit_device_use,
)
from pisac_bench.agents.registry import make_agent
from pisac_bench.cli import main
from pisac_bench.harness.run.check_agent import check_agent
from pisac_bench.replay import ReplayBuffer
from tests.agents import custom_agents
from tests.fakes import make_fake_env, random_pixel_batch

KINDS = {"host read": HOST_READ, "data-dependent": DATA_DEPENDENT, "default device": DEFAULT_DEVICE}


class _Scale(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        ctx.save_for_backward(torch.zeros(1))  # expect: default device
        return x * 2

    @staticmethod
    def backward(ctx, grad):
        if grad.sum() > 0:  # expect: host read
            grad = grad * 1.0
        return grad * 2


def _costly_update():
    x = torch.linspace(-1, 1, 12, device="cpu").reshape(3, 4).requires_grad_()
    y = _Scale.apply(x)
    loss = y.square().mean()
    loss.backward()
    mask = x > 0
    _ = x[mask]  # expect: data-dependent
    _ = torch.where(mask)  # expect: data-dependent
    _ = torch.where(mask, x, 0.0)
    _ = torch.unique(mask)  # expect: data-dependent
    _ = mask.nonzero()  # expect: data-dependent
    repeats = torch.tensor([1, 2, 0], device=x.device)
    _ = torch.repeat_interleave(x, repeats, dim=0)  # expect: data-dependent
    _ = x[torch.arange(2, device=x.device)]
    _ = torch.as_tensor(x)
    _ = torch.as_tensor([1.0, 2.0])  # expect: default device
    _ = torch.as_tensor([1.0, 2.0], device=x.device)
    _ = torch.randn(3, generator=None)  # expect: default device
    _ = torch.zeros_like(x)
    _ = loss.detach().item()  # expect: host read
    _ = float(loss.detach())  # expect: host read
    _ = loss.detach().cpu()  # expect: host read
    _ = x.detach().tolist()  # expect: host read
    optimizer = torch.optim.Adam([x], lr=1e-3)
    optimizer.step()  # Adam's own CPU step counter is torch's, not the update's


def _marked(*sources, marker="# expect:"):
    """``{(kind, line)}`` of the lines of functions or modules that end in ``MARKER KIND``."""
    expected = set()
    for source in sources:
        lines, first = inspect.getsourcelines(source)
        for offset, line in enumerate(lines):
            found = re.search(rf"{marker} (.+)$", line)
            if found:
                expected.add((KINDS[found.group(1).strip()], (first or 1) + offset))
    return expected


def test_the_audit_names_each_gpu_cost_at_its_line():
    audit = audit_device_use(_costly_update)
    got = set()
    for finding in audit.findings:
        path, line = finding.where.rsplit(":", 1)
        assert path == __file__, finding
        got.add((finding.kind, int(line)))
    assert got == _marked(_Scale.forward, _Scale.backward, _costly_update)


def test_findings_gather_across_calls_once_per_place():
    audit = DeviceAudit()
    for _ in range(3):
        audit_device_use(lambda: torch.ones(2, device="cpu").sum().item(), audit)
    (finding,) = audit.findings
    assert finding.kind == HOST_READ and finding.what == ".item()"
    with audit, pytest.raises(RuntimeError, match="already recording"):
        audit.__enter__()


PIXELS = spaces.Box(0, 255, (9, 84, 84), np.uint8)
STATES = spaces.Box(-np.inf, np.inf, (5,), np.float32)
ACTIONS = spaces.Box(-1, 1, (2,), np.float32)


def _state_batch(batch_size, window):
    rng = np.random.default_rng(0)
    buffer = ReplayBuffer((5,), np.float32, 2, 100, seed=0)
    buffer.add_reset(rng.normal(size=5).astype(np.float32))
    for _ in range(40):
        buffer.add_step(
            rng.uniform(-1, 1, 2), rng.uniform(), False, rng.normal(size=5).astype(np.float32)
        )
    return buffer.sample(batch_size, window)


@pytest.mark.parametrize(
    ("name", "options"),
    [
        ("state-sac", {}),
        ("sac", {}),
        ("sac", {"bf16": True, "channels_last": True}),
        ("pisac", {}),
        ("pisac", {"bf16": True, "channels_last": True}),
        ("pisac", {"mvsp": True}),
        ("pisac", {"generative": True}),
        ("pisac-rep-both", {}),
        ("pisac-rep-critic-grads", {}),
    ],
)
def test_reference_updates_wait_for_nothing_and_make_nothing_on_the_default_device(name, options):
    """update and pretrain_update: no finding; act: only the one host read its contract asks for
    (the action returned as a NumPy array)."""
    space = STATES if name == "state-sac" else PIXELS
    agent = make_agent(name, space, ACTIONS, seed=0, device="cpu", batch_size=4, **options)
    window = agent.window_agent_steps
    batch = _state_batch(4, window) if name == "state-sac" else random_pixel_batch(4, window, seed=0)
    training = DeviceAudit()
    audit_device_use(lambda: agent.pretrain_update(batch), training)
    audit_device_use(lambda: agent.update(batch), training)
    assert training.findings == []
    obs = np.asarray(batch.obs[0, 0])
    acting = audit_device_use(lambda: agent.act(obs, explore=True))
    audit_device_use(lambda: agent.act(obs, explore=False), acting)
    assert [(f.kind, f.what) for f in acting.findings] == [(HOST_READ, ".cpu()")]


def test_check_agent_lists_what_an_update_would_pay_for_on_a_gpu(capsys):
    name = "tests.agents.custom_agents:HostReadingAgent"
    report = check_agent(name, env_factory=make_fake_env)
    marked = _marked(custom_agents, marker="# device audit:")
    got = {(f.kind, int(f.where.rsplit(":", 1)[1])) for f in report.device_findings}
    assert got == marked and len(marked) == 2
    clean = check_agent("tests.agents.custom_agents:RandomStateAgent", env_factory=make_fake_env)
    assert clean.device_findings == []
    assert main(["check-agent", name, "--random-agent-steps", "10", "--agent-steps", "2"]) == 0
    out = capsys.readouterr().out
    assert "on a GPU, these calls in update would wait" in out and "host read: .item()" in out


def test_on_cuda_the_syncs_cuda_reports_are_host_reads(monkeypatch):
    """With CUDA (faked here: no GPU on this machine), the audit turns CUDA's sync debug mode to
    "warn" while it records, restores it after, and turns each sync warning into a finding at the
    line that caused it; other warnings pass through."""
    modes = []
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "get_sync_debug_mode", lambda: 0)
    monkeypatch.setattr(torch.cuda, "set_sync_debug_mode", modes.append)
    audit = DeviceAudit()
    with pytest.warns(UserWarning, match="unrelated"), audit:
        assert modes == ["warn"]
        line = inspect.currentframe().f_lineno + 1
        warnings.warn("called a synchronizing CUDA operation", UserWarning, stacklevel=1)
        warnings.warn("an unrelated warning", UserWarning, stacklevel=1)
    assert modes == ["warn", 0]
    (finding,) = audit.findings
    assert finding.kind == HOST_READ and finding.where == f"{__file__}:{line}"
