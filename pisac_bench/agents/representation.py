"""Representation PI-SAC: actor and/or critic on the CEB representation ``z_e^det``.

The paper's appendix "Representation PI-SAC": the actor, the critic or both take ``z_e^det`` (the
mean of the forward encoder's Z distribution) instead of the conv encoder's features.

Variants (``representation``), each a registered agent:

- ``actor`` (``pisac-rep-actor``): the actor takes ``z_e^det`` of the CEB objective's forward head;
  the critic the conv features, detached.
- ``critic`` (``pisac-rep-critic``): the critic takes ``z_e^det``; the actor the conv features.
- ``both`` (``pisac-rep-both``): each takes its own ``z_e^det``, of its own CEB objective (its own
  forward and backward heads); the two objectives train the one conv encoder (their losses are
  summed in one CEB step).
- ``critic_encoder_grads`` (``pisac-rep-critic-grads``): as ``critic``, but the critic's gradients
  reach the representation head and the conv encoder (its optimizer trains them too).

In the first three, no SAC loss trains the conv encoder or a head: the CEB objective(s) alone do.
The target critic takes ``z_e^det`` of the target encoder through a target copy of its head, both
soft-updated with ``tau`` after every SAC step. The SAC step is
:meth:`~pisac_bench.agents.sac.PixelSAC.sac_step` with the inputs of :meth:`actor_input` and
:meth:`critic_input`.

Where the released PI-SAC differs (see docs/agents.md): a representation head takes no actions,
since ``z_e^det`` must be a function of the observation alone when acting; and its BatchNorm keeps
running statistics (the Keras default momentum, 0.99) that ``z_e^det`` is normalized with, while the
CEB objective itself normalizes with the batch's statistics as in PI-SAC.

``frozen_representation=True`` (the harness sets it for ``--init-representation``): the encoder and
the heads are loaded from another run (:meth:`RepresentationPISAC.load_representation`) and never
trained; there is no CEB step and no pre-training.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import torch
from gymnasium import spaces
from torch import nn

from pisac_bench.agents.ceb import CEBHead
from pisac_bench.agents.contract import Metrics
from pisac_bench.agents.losses import ema_update_
from pisac_bench.agents.pisac import PISAC, CEBObjective, PISACConfig
from pisac_bench.agents.sac import SACLearner
from pisac_bench.replay import Batch
from pisac_bench.tasks import TaskSpec

__all__ = [
    "REPRESENTATION_VARIANTS",
    "ActorRepresentationPISAC",
    "CriticGradsRepresentationPISAC",
    "CriticRepresentationPISAC",
    "RepresentationPISAC",
    "RepresentationPISACConfig",
]

#: The ``representation`` values: who takes ``z_e^det``.
REPRESENTATION_VARIANTS = ("actor", "critic", "both", "critic_encoder_grads")


@dataclass
class RepresentationPISACConfig(PISACConfig):
    """PI-SAC's config plus who takes the CEB representation."""

    representation: str = "both"
    """Who takes z_e^det: actor, critic, both or critic_encoder_grads (see the module docstring)."""
    action_conditioning: bool = False
    """Must stay False: z_e^det is computed from the observation alone when acting."""
    frozen_representation: bool = False
    """Encoder and heads loaded from another run and never trained (set by --init-representation)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        problems = []
        if self.representation not in REPRESENTATION_VARIANTS:
            problems.append(
                f"representation={self.representation!r} must be one of "
                f"{', '.join(REPRESENTATION_VARIANTS)}"
            )
        if self.action_conditioning:
            problems.append(
                "action_conditioning=true is not possible: the actor has no future actions when "
                "it acts on z_e^det; leave it false"
            )
        if self.generative:
            problems.append("generative=true: Representation PI-SAC uses the contrastive CEB")
        if self.frozen_representation and self.representation == "critic_encoder_grads":
            problems.append("a frozen representation cannot also be trained by the critic")
        if problems:
            raise ValueError(f"{type(self).__name__} options: {'; '.join(problems)}")

    @property
    def actor_takes_z(self) -> bool:
        """Whether the actor takes ``z_e^det`` (else the conv features)."""
        return self.representation in ("actor", "both")

    @property
    def critic_takes_z(self) -> bool:
        """Whether the critic takes ``z_e^det`` (else the conv features, detached)."""
        return self.representation != "actor"


@dataclass
class _ActorConfig(RepresentationPISACConfig):
    """:class:`RepresentationPISACConfig` with ``representation="actor"``."""

    representation: str = "actor"
    """Who takes z_e^det (here: the actor)."""


@dataclass
class _CriticConfig(RepresentationPISACConfig):
    """:class:`RepresentationPISACConfig` with ``representation="critic"``."""

    representation: str = "critic"
    """Who takes z_e^det (here: the critic)."""


@dataclass
class _CriticGradsConfig(RepresentationPISACConfig):
    """:class:`RepresentationPISACConfig` with ``representation="critic_encoder_grads"``."""

    representation: str = "critic_encoder_grads"
    """Who takes z_e^det (here: the critic, whose gradients reach the encoder)."""


class RepresentationPISAC(PISAC):
    """Representation PI-SAC (``pisac-rep-both`` by default); see the module docstring."""

    config_class = RepresentationPISACConfig
    cfg: RepresentationPISACConfig

    def _learner(self) -> SACLearner:
        cfg = self.cfg
        actor_dim = cfg.z_dim if cfg.actor_takes_z else cfg.feature_dim
        critic_dim = cfg.z_dim if cfg.critic_takes_z else cfg.feature_dim
        return SACLearner(actor_dim, self.action_dim, cfg, (), critic_feature_dim=critic_dim)

    def _build_ceb_heads(self, forward_cond: int, backward_cond: int) -> None:
        self.forward_head, self.backward_head = self._ceb_head_pair(
            forward_cond, backward_cond, running_stats=True
        )
        self.critic_objective: CEBObjective | None = None
        if self.cfg.representation == "both":
            forward, backward = self._ceb_head_pair(forward_cond, backward_cond, running_stats=True)
            self.critic_objective = CEBObjective("ceb_critic", forward, backward)

    def _build(self, observation_space: spaces.Space) -> None:
        super()._build(observation_space)
        cfg = self.cfg
        self.actor_head: CEBHead | None = self.forward_head if cfg.actor_takes_z else None
        self.critic_head: CEBHead | None = None
        if self.critic_objective is not None:
            self.critic_head = self.critic_objective.forward_head
        elif cfg.critic_takes_z:
            self.critic_head = self.forward_head
        self.target_critic_head: CEBHead | None = None
        if self.critic_head is not None:
            self.target_critic_head = copy.deepcopy(self.critic_head).requires_grad_(False)
        if cfg.representation == "critic_encoder_grads":
            assert self.critic_head is not None
            self.sac.train_with_critic([*self.encoder.parameters(), *self.critic_head.parameters()])
        if cfg.frozen_representation:
            for module in self.representation_modules().values():
                module.requires_grad_(False)

    def ceb_objectives(self) -> list[CEBObjective]:
        """The actor's (or the one) objective, then the critic's with ``both``."""
        objectives = super().ceb_objectives()
        return objectives if self.critic_objective is None else [*objectives, self.critic_objective]

    def _modules(self) -> dict[str, nn.Module]:
        modules = super()._modules()
        if self.critic_objective is not None:
            modules["critic_forward_head"] = self.critic_objective.forward_head
            modules["critic_backward_head"] = self.critic_objective.backward_head
        if self.target_critic_head is not None:
            modules["target_critic_head"] = self.target_critic_head
        return modules

    def representation_modules(self) -> dict[str, nn.Module]:
        """What ``--init-representation`` loads and freezes, by state-dict name.

        The conv encoders and the heads the actor and critic take ``z_e^det`` from.
        """
        modules = self._modules()
        names = [
            "encoder",
            "target_encoder",
            "forward_head",
            "critic_forward_head",
            "target_critic_head",
        ]
        return {name: modules[name] for name in names if name in modules}

    def actor_input(self, features: torch.Tensor) -> torch.Tensor:
        """What the actor takes of conv features ``(B, F)``: ``z_e^det`` ``(B, Z)`` or them."""
        return features if self.actor_head is None else self.actor_head.representation(features)

    def critic_input(self, features: torch.Tensor, *, target: bool = False) -> torch.Tensor:
        """What the (target) critic takes of (target) conv features ``(B, F)``."""
        head = self.target_critic_head if target else self.critic_head
        return features if head is None else head.representation(features)

    def critic_trains_encoder(self) -> bool:
        """Only with ``critic_encoder_grads``; else the CEB objective(s) alone train it."""
        return self.cfg.representation == "critic_encoder_grads"

    def update_target_encoders(self) -> None:
        """The target encoder and the target critic head (none when frozen: nothing moves)."""
        if self.cfg.frozen_representation:
            return
        super().update_target_encoders()
        if self.target_critic_head is not None and self.critic_head is not None:
            ema_update_(self.target_critic_head, self.critic_head, self.cfg.tau)

    def update(self, batch: Batch) -> Metrics:
        """The SAC step, then (unless frozen) the CEB step on the same batch."""
        if not self.cfg.frozen_representation:
            return super().update(batch)
        metrics = self.sac_step(self.prepare_window(batch.obs, (0, 1)), batch)
        self.num_updates += 1
        return metrics

    def pretrain_updates(self, task: TaskSpec | None) -> int:
        """PI-SAC's CEB pre-training steps; none for a frozen representation."""
        return 0 if self.cfg.frozen_representation else super().pretrain_updates(task)

    def load_representation(self, source_state: dict[str, Any]) -> list[str]:
        """Copy the encoder and representation heads of another run's agent state and keep them.

        ``source_state`` is a :meth:`state_dict` of a Representation PI-SAC agent. The conv encoder
        (online and target) takes the source's ``encoder``; the actor's head the source's
        ``forward_head``, the critic's heads (online and target) the source's
        ``critic_forward_head`` when it has one, else its ``forward_head``: a one-head source gives
        one ``z_e^det`` to both. Returns the names of the loaded modules.

        Raises:
            ValueError: this agent is not ``frozen_representation``, or a part is missing from the
                source or has another shape (other observations or encoder sizes); nothing is
                copied then.
        """
        if not self.cfg.frozen_representation:
            raise ValueError("load_representation needs frozen_representation=true")
        critic_source = (
            "critic_forward_head" if "critic_forward_head" in source_state else "forward_head"
        )
        sources = {
            "encoder": "encoder",
            "target_encoder": "encoder",
            "forward_head": "forward_head",
            "critic_forward_head": critic_source,
            "target_critic_head": critic_source,
        }
        targets = self.representation_modules()
        if self.actor_head is None:  # the critic variant's head is forward_head
            sources["forward_head"] = critic_source
        problems = []
        for name, module in targets.items():
            given = source_state.get(sources[name])
            if not isinstance(given, dict):
                problems.append(f"the source has no {sources[name]!r} (for {name})")
                continue
            for key, tensor in module.state_dict().items():
                other = given.get(key)
                if not isinstance(other, torch.Tensor) or other.shape != tensor.shape:
                    got = "missing" if not isinstance(other, torch.Tensor) else tuple(other.shape)
                    problems.append(f"{sources[name]}.{key}: source {got}, here {tuple(tensor.shape)}")
        if problems:
            raise ValueError(
                "the source representation does not fit this agent (other observation shapes or "
                "encoder/head sizes?): " + "; ".join(problems)
            )
        for name, module in targets.items():
            module.load_state_dict(source_state[sources[name]])
        return list(targets)


class ActorRepresentationPISAC(RepresentationPISAC):
    """Representation PI-SAC, the actor on ``z_e^det`` (``pisac-rep-actor``)."""

    config_class = _ActorConfig


class CriticRepresentationPISAC(RepresentationPISAC):
    """Representation PI-SAC, the critic on ``z_e^det`` (``pisac-rep-critic``)."""

    config_class = _CriticConfig


class CriticGradsRepresentationPISAC(RepresentationPISAC):
    """Representation PI-SAC, the critic on ``z_e^det`` and its gradients reaching the encoder.

    Registered as ``pisac-rep-critic-grads``.
    """

    config_class = _CriticGradsConfig
