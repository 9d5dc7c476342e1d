"""The SAC learner shared by the three reference agents: its config, networks and three steps.

The update order is the released code's (TF-Agents SAC inside PI-SAC); see :mod:`pisac_bench.agents.sac`.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from pisac_bench.agents.losses import (
    actor_loss,
    critic_loss,
    ema_update_,
    sac_critic_target,
    temperature_loss,
)
from pisac_bench.agents.networks import Actor, TwinCritic
from pisac_bench.agents.optim import adam
from pisac_bench.agents.options import in_range

__all__ = ["SACConfig", "SACLearner"]


@dataclass
class SACConfig:
    """Hyperparameters of SAC (the released PI-SAC code's defaults)."""

    gamma: float = 0.99
    """Discount per agent step."""
    tau: float = 0.005
    """Soft-update rate of the target critics and target encoder, every update."""
    lr: float = 3e-4
    """Adam learning rate of every optimizer."""
    batch_size: int = 256
    """Windows per update."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layers of the actor and critic MLPs."""
    init_log_alpha: float = 0.0
    """Initial log temperature."""
    target_entropy: float | None = None
    """Temperature target; None is -dim(A)/2."""
    log_std_bounds: tuple[float, float] | None = None
    """Clamp of the actor's raw log std; None (the released code) is no clamp."""
    feature_dim: int = 50
    """Encoder output size (pixel agents)."""
    augment: bool = True
    """Random shift of +-4 pixels (pixel agents)."""
    bf16: bool = False
    """bf16 autocast of the conv encoder (pixel agents); the MLPs stay float32."""
    channels_last: bool = False
    """channels_last memory format for the conv encoder (pixel agents)."""
    compile_encoder: bool = False
    """torch.compile the conv encoder's input scaling and FRN+TLU layers into fused kernels (pixel
    agents; inductor needs a C++ compiler on CPU, Triton on GPU). The first updates pay the compile
    time; results are close to, not bitwise equal to, the eager ones."""

    def __post_init__(self) -> None:
        in_range(self, gamma=(0.0, 1.0, False), tau=(0.0, 1.0, False), lr=(0.0, math.inf, False))
        if self.log_std_bounds is not None and not self.log_std_bounds[0] < self.log_std_bounds[1]:
            raise ValueError(
                f"log_std_bounds {list(self.log_std_bounds)} must be [low, high], low < high"
            )


class SACLearner(nn.Module):
    """Actor, twin critics, target critics and temperature, with their optimizers.

    ``encoder_params`` are trained by the critic optimizer too (the pixel agents' conv encoder).
    The critics take inputs of ``critic_feature_dim`` (default ``feature_dim``, the actor's).
    """

    def __init__(
        self,
        feature_dim: int,
        action_dim: int,
        cfg: SACConfig,
        encoder_params: Iterable[nn.Parameter] = (),
        critic_feature_dim: int | None = None,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        critic_dim = feature_dim if critic_feature_dim is None else critic_feature_dim
        self.actor = Actor(feature_dim, action_dim, cfg.hidden, cfg.log_std_bounds)
        self.critic = TwinCritic(critic_dim, action_dim, cfg.hidden)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(float(cfg.init_log_alpha)))
        self.target_entropy = (
            -action_dim / 2.0 if cfg.target_entropy is None else float(cfg.target_entropy)
        )
        self.critic_opt = adam([*self.critic.parameters(), *encoder_params], lr=cfg.lr)
        self.actor_opt = adam(self.actor.parameters(), lr=cfg.lr)
        self.alpha_opt = adam([self.log_alpha], lr=cfg.lr)

    def train_with_critic(self, params: Iterable[nn.Parameter]) -> None:
        """Let the critic optimizer also train ``params`` (modules that feed the critic)."""
        self.critic_opt.add_param_group({"params": list(params)})

    @property
    def alpha(self) -> torch.Tensor:
        """The temperature ``exp(log_alpha)``, detached."""
        return self.log_alpha.detach().exp()

    def critic_step(
        self,
        features: torch.Tensor,
        actions: torch.Tensor,
        rewards: torch.Tensor,
        discounts: torch.Tensor,
        next_features: torch.Tensor,
        next_target_features: torch.Tensor,
        generator: torch.Generator | None,
    ) -> dict[str, torch.Tensor]:
        """One critic gradient step.

        Args:
            features: ``(B, F)`` online features of ``s`` (with the encoder's graph, if any).
            actions, rewards, discounts: ``(B, A)``, ``(B,)``, ``(B,)``.
            next_features: ``(B, F)`` online features of ``s'`` (for the next action).
            next_target_features: ``(B, F)`` target-encoder features of ``s'``.
            generator: random generator of the next-action sample.
        """
        with torch.no_grad():
            next_action, next_log_prob = self.actor.sample(next_features, generator)
            next_q1, next_q2 = self.target_critic(next_target_features, next_action)
            target = sac_critic_target(
                rewards, discounts, next_q1, next_q2, next_log_prob, self.alpha, self.cfg.gamma
            )
        q1, q2 = self.critic(features, actions)
        loss = critic_loss(q1, q2, target)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        return {"loss/critic": loss.detach(), "train/q1": q1.detach().mean()}

    def actor_and_alpha_step(
        self,
        features: torch.Tensor,
        generator: torch.Generator | None,
        critic_features: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """One actor step then one temperature step, on detached features ``(B, F)``.

        The critics judge the actor's actions on ``critic_features`` (default ``features``).
        """
        features = features.detach()
        critic_in = features if critic_features is None else critic_features.detach()
        action, log_prob = self.actor.sample(features, generator)
        q1, q2 = self.critic(critic_in, action)
        loss_actor = actor_loss(log_prob, q1, q2, self.alpha)
        self.actor_opt.zero_grad(set_to_none=True)
        loss_actor.backward()
        self.actor_opt.step()
        # The critic received gradients from the actor loss; they are not applied (zeroed next step).
        with torch.no_grad():
            _, fresh_log_prob = self.actor.sample(features, generator)
        loss_alpha = temperature_loss(self.log_alpha, fresh_log_prob, self.target_entropy)
        self.alpha_opt.zero_grad(set_to_none=True)
        loss_alpha.backward()
        self.alpha_opt.step()
        return {
            "loss/actor": loss_actor.detach(),
            "loss/alpha": loss_alpha.detach(),
            "train/alpha": self.alpha,
            "train/entropy": -fresh_log_prob.mean(),
        }

    def update_target_critic(self) -> None:
        """Soft update of the target critics."""
        ema_update_(self.target_critic, self.critic, self.cfg.tau)

    def optimizer_state(self) -> dict[str, Any]:
        """The optimizers' state dicts."""
        return {
            "critic_opt": self.critic_opt.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
        }

    def load_optimizer_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`optimizer_state`."""
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
