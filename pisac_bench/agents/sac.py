"""SAC, shared by the three reference agents, and SAC from pixels (``sac``) and states (``state-sac``).

The update order is the released code's (TF-Agents SAC inside PI-SAC):

1. critic step: target ``r + gamma * d * (min target Q(s', a') - alpha * log pi(a'|s'))`` with ``a'``
   from the actor on the online features of ``s'`` and the target critics on the target encoder's;
   loss ``0.5 * (MSE1 + MSE2)``; its gradients train the critics and the encoder;
2. actor step on the features of ``s`` from step 1 (computed before the critic's update), detached,
   against the just-updated critics (the released ``train_pix``);
3. temperature step with a fresh sample of the updated actor, ``H = -dim(A) / 2``;
4. soft update of the target critics and the target encoder, ``tau = 0.005``.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from pisac_bench.agents.augment import draw_shifts, shift_images
from pisac_bench.agents.contract import Agent, Metrics
from pisac_bench.agents.device import autocast, bf16_emulation, resolve_device
from pisac_bench.agents.losses import (
    ema_update_,
)
from pisac_bench.agents.networks import ConvEncoder
from pisac_bench.agents.options import config_from_options
from pisac_bench.agents.sac_learner import SACConfig, SACLearner
from pisac_bench.replay import Batch

__all__ = ["AugmentedWindow", "PixelSAC", "SACConfig", "SACLearner", "StateSAC"]

#: Pixels of the random shift (the released code's padding).
SHIFT_PAD = 4


def _action_dim(action_space: spaces.Space) -> int:
    if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
        raise ValueError(f"SAC needs a 1-d Box action space, got {action_space}")
    if not (np.all(action_space.low == -1) and np.all(action_space.high == 1)):
        raise ValueError(f"SAC's tanh policy needs actions in [-1, 1], got {action_space}")
    return int(action_space.shape[0])


class _SACAgentBase(Agent):
    """Construction, seeding, ``act`` and state dicts shared by the reference agents."""

    config_class: type = SACConfig
    sac: SACLearner

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        *,
        seed: int = 0,
        device: str | torch.device | None = None,
        **config: Any,
    ) -> None:
        self.cfg = config_from_options(self.config_class, config)
        self.batch_size = self.cfg.batch_size
        self.device = resolve_device(device)
        self.action_dim = _action_dim(action_space)
        self.observation_space = observation_space
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self.num_updates = 0
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self._build(observation_space)
        for module in self._modules().values():
            module.to(self.device)
        if self.cfg.bf16 and self.obs_kind == "pixels":  # bf16 autocasts the conv encoder only
            if (reason := bf16_emulation(self.device)) is not None:
                warnings.warn(f"bf16=true on {self.device}: {reason}", RuntimeWarning, stacklevel=2)

    def _build(self, observation_space: spaces.Space) -> None:
        raise TypeError(f"{type(self).__name__} must define _build()")

    def _modules(self) -> dict[str, nn.Module]:
        return {"sac": self.sac}

    def _features(self, obs: torch.Tensor) -> torch.Tensor:
        return obs

    @torch.no_grad()
    def act(self, obs: np.ndarray, *, explore: bool) -> np.ndarray:
        """One action for one observation (see :class:`Agent`)."""
        x = torch.as_tensor(np.asarray(obs), device=self.device).unsqueeze(0)
        features = self._features(x)
        if explore:
            action, _ = self.sac.actor.sample(features, self.generator)
        else:
            action = self.sac.actor.deterministic(features)
        return action[0].float().cpu().numpy()

    def state_dict(self) -> dict[str, Any]:
        """Weights, optimizer states, the generator state and the update count."""
        state: dict[str, Any] = {name: m.state_dict() for name, m in self._modules().items()}
        state["optimizers"] = self._optimizer_state()
        state["generator"] = self.generator.get_state()
        state["num_updates"] = self.num_updates
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        for name, module in self._modules().items():
            module.load_state_dict(state[name])
        self._load_optimizer_state(state["optimizers"])
        self.generator.set_state(state["generator"])
        self.num_updates = int(state["num_updates"])

    def _optimizer_state(self) -> dict[str, Any]:
        return self.sac.optimizer_state()

    def _load_optimizer_state(self, state: dict[str, Any]) -> None:
        self.sac.load_optimizer_state(state)


class StateSAC(_SACAgentBase):
    """SAC from flattened states (``state-sac``): no encoder, the MLPs on the state vector."""

    obs_kind = "states"
    window_agent_steps = 2

    def _build(self, observation_space: spaces.Space) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"state-sac needs a 1-d Box observation space, got {observation_space}")
        self.sac = SACLearner(int(observation_space.shape[0]), self.action_dim, self.cfg)

    def _features(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.float()

    def update(self, batch: Batch) -> Metrics:
        """One SAC step on transitions ``batch.obs[:, 0] -> batch.obs[:, 1]``."""
        obs = batch.obs.float()
        s, s_next = obs[:, 0], obs[:, 1]
        metrics = self.sac.critic_step(
            s,
            batch.actions[:, 0],
            batch.rewards[:, 0],
            batch.discounts[:, 0],
            s_next,
            s_next,
            self.generator,
        )
        metrics |= self.sac.actor_and_alpha_step(s, self.generator)
        self.sac.update_target_critic()
        self.num_updates += 1
        return metrics


@dataclass(frozen=True)
class AugmentedWindow:
    """The stacks an update encodes, by their position in the sampled window.

    ``crops``: the (randomly shifted) uint8 stacks ``(B, C, H, W)``; ``units``: the same stacks as the
    encoder's input (``pixels / 255`` in its compute dtype and memory format, see
    :meth:`~pisac_bench.agents.networks.ConvEncoder.units`), made once and shared by every encoder.
    """

    crops: dict[int, torch.Tensor]
    units: dict[int, torch.Tensor]


class PixelSAC(_SACAgentBase):
    """SAC from pixels (``sac``, the paper's baseline): conv encoder, random-shift augmentation.

    The critic's gradients train the encoder, the actor's do not; the target encoder is a soft
    copy (``tau``) updated with the target critics.
    """

    obs_kind = "pixels"
    window_agent_steps = 2
    #: Window positions whose stacks an update encodes: the transition's x0 and x1.
    encoded_positions: tuple[int, ...] = (0, 1)

    def _build(self, observation_space: spaces.Space) -> None:
        shape = getattr(observation_space, "shape", None)
        if shape is None or len(shape) != 3 or shape[1] != shape[2]:
            raise ValueError(
                f"{type(self).__name__} needs (C, H, H) pixel observations, got {observation_space}"
            )
        self.encoder = ConvEncoder(
            shape[0], shape[1], feature_dim=self.cfg.feature_dim, compiled=self.cfg.compile_encoder
        )
        if self.cfg.channels_last:
            self.encoder = self.encoder.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.target_encoder = copy.deepcopy(self.encoder).requires_grad_(False)
        self.sac = self._learner()

    def _learner(self) -> SACLearner:
        """The SAC learner on the encoder's features; the critic's gradients train the encoder."""
        return SACLearner(self.cfg.feature_dim, self.action_dim, self.cfg, self.encoder.parameters())

    def _modules(self) -> dict[str, nn.Module]:
        return {"sac": self.sac, "encoder": self.encoder, "target_encoder": self.target_encoder}

    def units(self, pixels: torch.Tensor) -> torch.Tensor:
        """Stacks ``(B, C, H, W)`` in [0, 255] -> the encoders' input.

        ``pixels / 255`` in the conv's compute dtype, channels_last when ``channels_last``.
        """
        with autocast(self.device, self.cfg.bf16):
            return self.encoder.units(pixels, self.cfg.channels_last)

    def encode_units(self, encoder: ConvEncoder, units: torch.Tensor) -> torch.Tensor:
        """Features ``(B, F)`` float32 of :meth:`units` ``(B, C, H, W)``.

        bf16 autocast (``bf16=True``) covers the conv encoder only: the MLPs, losses and the tanh
        squashing stay in float32, where bf16 rounding would move the actor's log probabilities.
        """
        with autocast(self.device, self.cfg.bf16):
            return encoder.forward_units(units).float()

    def encode(self, encoder: ConvEncoder, pixels: torch.Tensor) -> torch.Tensor:
        """Features ``(B, F)`` float32 of stacks ``(B, C, H, W)`` in [0, 255]."""
        return self.encode_units(encoder, self.units(pixels))

    def _features(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor_input(self.encode(self.encoder, obs))

    def actor_input(self, features: torch.Tensor) -> torch.Tensor:
        """What the actor takes of conv features ``(B, F)``: here the features themselves."""
        return features

    def critic_input(self, features: torch.Tensor, *, target: bool = False) -> torch.Tensor:
        """What the (target) critic takes of (target) conv features ``(B, F)``: here the features."""
        return features

    def critic_trains_encoder(self) -> bool:
        """Whether the critic's gradients train the conv encoder (they do here)."""
        return True

    def update_target_encoders(self) -> None:
        """Step 4's soft update of the target encoder."""
        ema_update_(self.target_encoder, self.encoder, self.cfg.tau)

    def crop_window(self, obs: torch.Tensor, positions: Sequence[int]) -> dict[int, torch.Tensor]:
        """The stacks at ``positions`` of a window batch ``(B, W, C, H, W)``, each randomly shifted.

        Shifts are drawn for every stack of the window, ``(B * W, 2)`` in batch-major order (the
        random numbers of shifting the flattened window as one batch), and only the stacks at
        ``positions`` are cropped. Returns uint8 ``(B, C, H, W)`` per position; unshifted slices
        when ``augment=False``.
        """
        if not self.cfg.augment:
            return {k: obs[:, k] for k in positions}
        b, w = obs.shape[:2]
        shifts = draw_shifts(b * w, SHIFT_PAD, self.generator, obs.device).view(b, w, 2)
        return {k: shift_images(obs[:, k], shifts[:, k], SHIFT_PAD, validate=False) for k in positions}

    def prepare_window(
        self, obs: torch.Tensor, positions: Sequence[int] | None = None
    ) -> AugmentedWindow:
        """:meth:`crop_window` of ``positions`` and their :meth:`units`.

        ``positions`` defaults to :attr:`encoded_positions`. Shifts are drawn for the first :attr:`window_agent_steps` stacks of ``obs``, whichever
        positions are cropped, so the random stream does not depend on ``positions``.
        """
        if positions is None:
            positions = self.encoded_positions
        crops = self.crop_window(obs[:, : self.window_agent_steps], positions)
        return AugmentedWindow(crops, {k: self.units(v) for k, v in crops.items()})

    def sac_step(self, window: AugmentedWindow, batch: Batch) -> dict[str, torch.Tensor]:
        """Steps 1-4 of the module docstring on the window's x0 and x1.

        The actor and the critics take :meth:`actor_input` and :meth:`critic_input` of the conv
        features (the features themselves here; Representation PI-SAC's ``z_e^det``).
        """
        x0, x1 = window.units[0], window.units[1]
        with torch.no_grad():
            next_actor_in = self.actor_input(self.encode_units(self.encoder, x1))
            next_target_in = self.critic_input(self.encode_units(self.target_encoder, x1), target=True)
        with torch.set_grad_enabled(self.critic_trains_encoder()):
            features = self.encode_units(self.encoder, x0)
            critic_in = self.critic_input(features)
        with torch.no_grad():
            actor_in = self.actor_input(features)
        metrics = self.sac.critic_step(
            critic_in,
            batch.actions[:, 0],
            batch.rewards[:, 0],
            batch.discounts[:, 0],
            next_actor_in,
            next_target_in,
            self.generator,
        )
        # The released code's actor sees the features of x0 from before the critic's update.
        metrics |= self.sac.actor_and_alpha_step(actor_in, self.generator, critic_features=critic_in)
        self.sac.update_target_critic()
        self.update_target_encoders()
        return metrics

    def update(self, batch: Batch) -> Metrics:
        """One SAC step on the first transition of each window."""
        metrics = self.sac_step(self.prepare_window(batch.obs), batch)
        self.num_updates += 1
        return metrics
