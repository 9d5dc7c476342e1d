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
from pisac_bench.agents.latent_geometry import code_rms, nearest_other_kl, unit_gaussian_kl
from pisac_bench.agents.losses import (
    catgen,
    ceb_loss,
    ceb_residual,
    ema_update_,
    generative_prediction_loss,
)
from pisac_bench.agents.optim import adam
from pisac_bench.agents.options import in_range
from pisac_bench.agents.sac import SHIFT_PAD, AugmentedWindow, PixelSAC, SACConfig
from pisac_bench.replay import Batch
from pisac_bench.tasks import TaskSpec

__all__ = ["CEBObjective", "PISAC", "PISACConfig"]

#: Agent steps predicted: y0 is 3 agent steps after x0 (the released code's default).
PREDICT_AGENT_STEPS = 3


@dataclass(frozen=True)
class CEBObjective:
    """One CEB(X;Y) objective: its forward head ``e(z|x)`` and backward head ``b(z|y)``.

    ``name`` names its metrics (``loss/NAME``, ``NAME/I_YZ_y0_nats``, ...).
    """

    name: str
    forward_head: CEBHead
    backward_head: CEBHead


@dataclass(frozen=True)
class _CEBInputs:
    """What every objective of one CEB step reads.

    x0's online features ``(B, F)`` (with their graph), the backward encoder's features of y0 and
    y1 ``(B, F)`` (y1 None for MVSP), the actions ``(B, 3A)``, the rewards of y0 and y1 ``(B, 3)``,
    and y0's pixels ``(B, C, H, W)``.
    """

    x0_features: torch.Tensor
    actions: torch.Tensor
    rewards_y0: torch.Tensor
    rewards_y1: torch.Tensor
    y0_pixels: torch.Tensor
    y0_features: torch.Tensor
    y1_features: torch.Tensor | None


@torch.no_grad()
def _code_geometry(
    forward_mean: torch.Tensor, backward_mean0: torch.Tensor, backward_mean1: torch.Tensor | None
) -> dict[str, torch.Tensor]:
    """Diagnostics of where the heads put their codes (:mod:`~pisac_bench.agents.latent_geometry`).

    ``z_mean_rms``: the size of ``e(z|x0)``'s means against the unit noise;
    ``KL_b_y0_nearest_other_nats``: the mean over the batch of the KL from ``b(z|y0_i)`` to the
    nearest other ``b(z|y0_j)`` (CatGen's margin); ``KL_b_y0_b_y1_nats``: the mean of
    ``KL(b(z|y0) || b(z|y1))``, how far one agent step moves the target's code (with y1 only).
    Means ``(B, Z)``; scalars out; nothing here reaches the loss or draws random numbers.
    """
    terms = {
        "z_mean_rms": code_rms(forward_mean),
        "KL_b_y0_nearest_other_nats": nearest_other_kl(backward_mean0).mean(),
    }
    if backward_mean1 is not None:
        terms["KL_b_y0_b_y1_nats"] = unit_gaussian_kl(backward_mean0, backward_mean1).mean()
    return terms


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
        self._build_ceb_heads(forward_cond, backward_cond)
        self.backward_encoder = copy.deepcopy(self.encoder).requires_grad_(False)
        self.decoder: Decoder | None = None
        if cfg.generative:
            channels = int(observation_space.shape[0])  # type: ignore[index]
            self.decoder = Decoder(cfg.z_dim, channels, n, int(observation_space.shape[1]))  # type: ignore[index]
        params = list(self.encoder.parameters())
        for objective in self.ceb_objectives():
            params += [*objective.forward_head.parameters(), *objective.backward_head.parameters()]
        if self.decoder is not None:
            params += list(self.decoder.parameters())
        self.ceb_opt = adam(params, lr=cfg.ceb_lr)

    def _ceb_head_pair(
        self, forward_cond: int, backward_cond: int, running_stats: bool = False
    ) -> tuple[CEBHead, CEBHead]:
        """A forward head ``e(z|x)`` and a backward head ``b(z|y)`` of the config's sizes."""
        cfg = self.cfg
        return (
            CEBHead(cfg.feature_dim, forward_cond, cfg.z_dim, cfg.ceb_hidden, running_stats),
            CEBHead(cfg.feature_dim, backward_cond, cfg.z_dim, cfg.ceb_hidden),
        )

    def _build_ceb_heads(self, forward_cond: int, backward_cond: int) -> None:
        """The heads of :meth:`ceb_objectives` (PI-SAC: one pair)."""
        self.forward_head, self.backward_head = self._ceb_head_pair(forward_cond, backward_cond)

    def ceb_objectives(self) -> list[CEBObjective]:
        """The CEB objectives one CEB step trains, all on the same conv encoder (PI-SAC: one)."""
        return [CEBObjective("ceb", self.forward_head, self.backward_head)]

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
        """One CEB gradient step on the window's x0, y0 and y1, then the EMA.

        The step minimizes the sum of every objective's loss.
        """
        cfg, n = self.cfg, PREDICT_AGENT_STEPS
        if cfg.mvsp:
            y0_pixels = random_shift(batch.obs[:, 0], pad=SHIFT_PAD, generator=self.generator)
            y0 = self.units(y0_pixels)
        else:
            y0_pixels, y0 = window.crops[n], window.units[n]
        x0_features = self.encode_units(self.encoder, window.units[0])
        with torch.no_grad():
            y0_features = self.encode_units(self.backward_encoder, y0)
            y1_features = None
            if not cfg.mvsp:
                y1_features = self.encode_units(self.backward_encoder, window.units[n + 1])
        inputs = _CEBInputs(
            x0_features=x0_features,
            actions=batch.actions[:, :n].flatten(1),
            rewards_y0=batch.rewards[:, :n],
            rewards_y1=batch.rewards[:, 1 : n + 1],
            y0_pixels=y0_pixels,
            y0_features=y0_features,
            y1_features=y1_features,
        )
        total: torch.Tensor | None = None
        metrics: dict[str, torch.Tensor] = {}
        for objective in self.ceb_objectives():
            loss, terms = self._objective_loss(objective, inputs)
            total = loss if total is None else total + loss
            metrics[f"loss/{objective.name}"] = loss.detach()
            metrics |= {f"{objective.name}/{key}": value for key, value in terms.items()}
        assert total is not None
        self.ceb_opt.zero_grad(set_to_none=True)
        total.backward()
        self.ceb_opt.step()
        ema_update_(self.backward_encoder, self.encoder, cfg.tau_backward)
        return metrics

    def _objective_loss(
        self, objective: CEBObjective, inputs: _CEBInputs
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """One objective's CEB loss (scalar, with its graph) and its detached terms."""
        cfg = self.cfg
        forward_mean = objective.forward_head(inputs.x0_features, inputs.actions)
        backward_mean0 = objective.backward_head(inputs.y0_features, inputs.rewards_y0)
        backward_mean1 = None
        if inputs.y1_features is not None:
            backward_mean1 = objective.backward_head(inputs.y1_features, inputs.rewards_y1)
        noise = torch.randn(forward_mean.shape, generator=self.generator, device=self.device)
        z = forward_mean + noise
        residual0 = ceb_residual(z, forward_mean, backward_mean0)
        if backward_mean1 is None:
            residual1 = torch.zeros_like(residual0)
        else:
            residual1 = ceb_residual(z, forward_mean, backward_mean1)
        terms: dict[str, torch.Tensor] = {}
        if self.decoder is not None:
            pixels, rewards = self.decoder(z)
            target = inputs.y0_pixels.float() / 255.0
            prediction_loss = generative_prediction_loss(pixels, target, rewards, inputs.rewards_y0)
            prediction_term = -prediction_loss
            terms["prediction_loss_y0"] = prediction_loss.detach().mean()
        else:
            prediction_term = catgen(z, backward_mean0)
            terms["I_YZ_y0_nats"] = prediction_term.detach().mean()
        loss = ceb_loss(residual0, prediction_term, residual1, cfg.beta, cfg.smoothing_weight)
        terms["I_XZ_given_Y_y0_nats"] = residual0.detach().mean()
        if backward_mean1 is not None:
            terms["I_XZ_given_Y_y1_nats"] = residual1.detach().mean()
            terms["I_YZ_y1_nats"] = catgen(z.detach(), backward_mean1.detach()).mean()
        terms |= _code_geometry(forward_mean, backward_mean0, backward_mean1)
        return loss, terms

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
