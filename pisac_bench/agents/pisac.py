"""PI-SAC: SAC from pixels plus the contrastive CEB predictive-information objective.

Each update samples windows of 5 consecutive agent steps ``t..t+4`` of one episode and shifts every
stack independently. With ``x0`` the stack at ``t``, ``x1`` at ``t+1``, ``y0`` at ``t+3`` (frames
``t+1..t+3``), ``y1`` at ``t+4``, ``a0`` the actions ``t..t+2`` and ``r0``/``r1`` the rewards
``t..t+2``/``t+1..t+3``:

1. the SAC step of :class:`~pisac_bench.agents.sac.PixelSAC` on ``(x0, a_t, r_t, x1)``;
2. the CEB step on the same batch: ``z ~ e(z | encoder(x0), a0)``, one reparameterized sample;
   backward encoders ``b(z | b_enc(y0), r0)`` and ``b(z | b_enc(y1), r1)``; loss
   ``mean(beta*(log e - log b0) - CatGen0 + w*beta*(log e - log b1))``, with its own Adam over the
   encoder and both heads; then ``b_enc <- EMA(encoder, tau_b = 0.05)``. ``b_enc`` is never trained.

CEB pre-training (``pretrain_update``) is the CEB step alone; the SAC target encoder is not updated.

Ablation switches (the paper's section 5): ``augment``, ``beta`` (0 = uncompressed),
``action_conditioning``, ``backward_rewards``, ``smoothing_weight`` (0 = the paper's equation),
``mvsp`` (multiview self-prediction: ``y0`` is a second random shift of ``x0`` and there is no
``y1`` term; with ``mvsp_future_rewards`` (the paper's main MVSP comparison) the forward head keeps
its actions and the backward head the future rewards ``r0``, without it (the appendix's variant)
neither) and ``generative`` (CatGen replaced by the released decoders of ``y0`` and ``r0`` from
``z``, loss ``sum_HW mean_C`` pixel squared error plus ``mean_R`` reward squared error, see
:func:`~pisac_bench.agents.losses.generative_prediction_loss`).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import torch
from gymnasium import spaces
from torch import nn

from pisac_bench.agents.augment import random_shift
from pisac_bench.agents.ceb import CEBHead, Decoder
from pisac_bench.agents.contract import Metrics
from pisac_bench.agents.losses import (
    catgen,
    ceb_loss,
    ceb_residual,
    ema_update_,
    generative_prediction_loss,
)
from pisac_bench.agents.options import in_range
from pisac_bench.agents.sac import SHIFT_PAD, AugmentedWindow, PixelSAC, SACConfig
from pisac_bench.replay import Batch
from pisac_bench.tasks import TaskSpec

__all__ = ["PISAC", "PISACConfig"]

#: Agent steps predicted: y0 is 3 agent steps after x0 (the released code's default).
PREDICT_AGENT_STEPS = 3


@dataclass
class PISACConfig(SACConfig):
    """SAC's hyperparameters plus the CEB objective's (the released code's defaults)."""

    beta: float = 0.01
    """Compression weight of the residual term; 0 is uncompressed."""
    smoothing_weight: float = 0.6
    """Weight w of the forward-smoothing term on y1; 0 is the paper's equation."""
    tau_backward: float = 0.05
    """EMA rate of the backward conv encoder, after every CEB step."""
    ceb_lr: float = 3e-4
    """Adam learning rate of the CEB optimizer."""
    z_dim: int = 50
    """Latent size."""
    ceb_hidden: tuple[int, ...] = (128, 128)
    """Hidden layers of the CEB heads."""
    action_conditioning: bool = True
    """Condition the forward encoder on the actions a_t..a_{t+2}."""
    backward_rewards: bool = True
    """Condition the backward encoder on the rewards."""
    mvsp: bool = False
    """Multiview self-prediction target instead of the future."""
    mvsp_future_rewards: bool = True
    """With ``mvsp``: still condition the forward head on the actions and the backward head on the
    future rewards (the paper's main MVSP comparison); False is the appendix's variant."""
    generative: bool = False
    """Generative variant: decode y0 and r0 from z instead of CatGen."""

    def __post_init__(self) -> None:
        super().__post_init__()
        in_range(
            self,
            beta=(0.0, math.inf, True),
            smoothing_weight=(0.0, 1.0, True),
            tau_backward=(0.0, 1.0, False),
            ceb_lr=(0.0, math.inf, False),
        )


class PISAC(PixelSAC):
    """PI-SAC (``pisac``); see the module docstring."""

    window_agent_steps = PREDICT_AGENT_STEPS + 2
    config_class = PISACConfig
    cfg: PISACConfig

    def _build(self, observation_space: spaces.Space) -> None:
        super()._build(observation_space)
        cfg, n = self.cfg, PREDICT_AGENT_STEPS
        if cfg.mvsp and not cfg.augment:
            raise ValueError("mvsp needs augment=True: its target is a second random shift of x0")
        # CEB encodes x0, y0 (t+3) and y1 (t+4), SAC x0 and x1; the stack at t+2 never.
        self.ceb_positions = (0,) if cfg.mvsp else (0, n, n + 1)
        self.encoded_positions = tuple(sorted({0, 1, *self.ceb_positions}))
        keeps_conditioning = not cfg.mvsp or cfg.mvsp_future_rewards
        forward_cond = n * self.action_dim if cfg.action_conditioning and keeps_conditioning else 0
        backward_cond = n if cfg.backward_rewards and keeps_conditioning else 0
        self.forward_head = CEBHead(cfg.feature_dim, forward_cond, cfg.z_dim, cfg.ceb_hidden)
        self.backward_head = CEBHead(cfg.feature_dim, backward_cond, cfg.z_dim, cfg.ceb_hidden)
        self.backward_encoder = copy.deepcopy(self.encoder).requires_grad_(False)
        params = [
            *self.encoder.parameters(),
            *self.forward_head.parameters(),
            *self.backward_head.parameters(),
        ]
        self.decoder: Decoder | None = None
        if cfg.generative:
            channels = int(observation_space.shape[0])  # type: ignore[index]
            self.decoder = Decoder(cfg.z_dim, channels, n, int(observation_space.shape[1]))  # type: ignore[index]
            params += list(self.decoder.parameters())
        self.ceb_opt = torch.optim.Adam(params, lr=cfg.ceb_lr)

    def _modules(self) -> dict[str, nn.Module]:
        modules = super()._modules()
        modules |= {
            "forward_head": self.forward_head,
            "backward_head": self.backward_head,
            "backward_encoder": self.backward_encoder,
        }
        if self.decoder is not None:
            modules["decoder"] = self.decoder
        return modules

    def _optimizer_state(self) -> dict[str, Any]:
        return {**super()._optimizer_state(), "ceb_opt": self.ceb_opt.state_dict()}

    def _load_optimizer_state(self, state: dict[str, Any]) -> None:
        super()._load_optimizer_state(state)
        self.ceb_opt.load_state_dict(state["ceb_opt"])

    def pretrain_updates(self, task: TaskSpec | None) -> int:
        """The task's CEB pre-training steps (0 for tasks outside the table)."""
        return 0 if task is None else task.ceb_pretrain_updates

    def ceb_step(self, window: AugmentedWindow, batch: Batch) -> dict[str, torch.Tensor]:
        """One CEB gradient step on the window's x0, y0 and y1, then the EMA."""
        cfg, n = self.cfg, PREDICT_AGENT_STEPS
        if cfg.mvsp:
            y0_pixels = random_shift(batch.obs[:, 0], pad=SHIFT_PAD, generator=self.generator)
            y0 = self.units(y0_pixels)
        else:
            y0_pixels, y0 = window.crops[n], window.units[n]
        a0 = batch.actions[:, :n].flatten(1)
        r0, r1 = batch.rewards[:, :n], batch.rewards[:, 1 : n + 1]
        forward_mean = self.forward_head(self.encode_units(self.encoder, window.units[0]), a0)
        with torch.no_grad():
            by0 = self.encode_units(self.backward_encoder, y0)
            by1 = None if cfg.mvsp else self.encode_units(self.backward_encoder, window.units[n + 1])
        backward_mean0 = self.backward_head(by0, r0)
        backward_mean1 = None if by1 is None else self.backward_head(by1, r1)
        noise = torch.randn(forward_mean.shape, generator=self.generator, device=self.device)
        z = forward_mean + noise
        residual0 = ceb_residual(z, forward_mean, backward_mean0)
        if backward_mean1 is None:
            residual1 = torch.zeros_like(residual0)
        else:
            residual1 = ceb_residual(z, forward_mean, backward_mean1)
        metrics: dict[str, torch.Tensor] = {}
        if self.decoder is not None:
            pixels, rewards = self.decoder(z)
            prediction_loss = generative_prediction_loss(pixels, y0_pixels.float() / 255.0, rewards, r0)
            prediction_term = -prediction_loss
            metrics["ceb/prediction_loss_y0"] = prediction_loss.detach().mean()
        else:
            prediction_term = catgen(z, backward_mean0)
            metrics["ceb/I_YZ_y0_nats"] = prediction_term.detach().mean()
        loss = ceb_loss(residual0, prediction_term, residual1, cfg.beta, cfg.smoothing_weight)
        self.ceb_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.ceb_opt.step()
        ema_update_(self.backward_encoder, self.encoder, cfg.tau_backward)
        metrics["loss/ceb"] = loss.detach()
        metrics["ceb/I_XZ_given_Y_y0_nats"] = residual0.detach().mean()
        if backward_mean1 is not None:
            metrics["ceb/I_XZ_given_Y_y1_nats"] = residual1.detach().mean()
            metrics["ceb/I_YZ_y1_nats"] = catgen(z.detach(), backward_mean1.detach()).mean()
        return metrics

    def update(self, batch: Batch) -> Metrics:
        """The SAC step, then the CEB step on the same (augmented) batch."""
        window = self.prepare_window(batch.obs)
        metrics = self.sac_step(window, batch)
        metrics |= self.ceb_step(window, batch)
        self.num_updates += 1
        return metrics

    def pretrain_update(self, batch: Batch) -> Metrics:
        """One CEB-only step (the SAC target encoder is not updated); x1 is not cropped."""
        return self.ceb_step(self.prepare_window(batch.obs, self.ceb_positions), batch)
