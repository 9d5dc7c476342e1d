"""Stable-Baselines3's SAC through pisac-bench's contract, in under 100 lines.

pisac-bench owns the env, replay and schedule; each ``update`` hands the harness's batch to SB3's own
``train`` through a one-batch stand-in for its replay buffer. Needs ``pip install stable-baselines3``:

    PYTHONPATH=docs/examples pisac-bench check-agent sb3_sac_agent:SB3SACAgent
    PYTHONPATH=docs/examples pisac-bench train --agent sb3_sac_agent:SB3SACAgent --task cartpole-swingup

For pixels, set ``obs_kind = "pixels"`` and pass ``policy="CnnPolicy"`` (SB3 scales the uint8 stacks).
"""

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from pisac_bench.agents import Agent


class _Spaces(gym.Env):
    """SB3 builds its networks from an env's spaces; this one is never stepped."""

    def __init__(self, observation_space, action_space):
        self.observation_space, self.action_space = observation_space, action_space


class _OneBatch:
    """Stands in for SB3's replay buffer: ``sample`` returns the batch the harness gave."""

    samples: ReplayBufferSamples

    def sample(self, batch_size, env=None):
        return self.samples


class SB3SACAgent(Agent):
    """SB3's SAC (its defaults: 256-256 MLPs, lr 3e-4, auto entropy) on the harness's batches."""

    obs_kind = "states"
    window_agent_steps = 2  # one transition (s, a, r, s') per window

    def __init__(
        self, observation_space, action_space, *, seed, device, batch_size=256, policy="MlpPolicy"
    ):
        self.batch_size, spaces = batch_size, _Spaces(observation_space, action_space)
        self.model = SAC(
            policy, spaces, batch_size=batch_size, learning_starts=0, seed=seed, device=device
        )
        self.model.set_logger(Logger(folder=None, output_formats=[]))
        self.model.replay_buffer = _OneBatch()  # type: ignore[assignment]

    def act(self, obs, *, explore):
        action, _ = self.model.predict(obs, deterministic=not explore)
        return np.asarray(action, dtype=np.float32)

    def update(self, batch):
        device = self.model.device
        self.model.replay_buffer.samples = ReplayBufferSamples(
            observations=batch.obs[:, 0].float().to(device),
            actions=batch.actions[:, 0].to(device),
            next_observations=batch.obs[:, 1].float().to(device),
            dones=(1.0 - batch.discounts[:, :1]).to(device),
            rewards=batch.rewards[:, :1].to(device),
        )
        self.model.train(gradient_steps=1, batch_size=self.batch_size)
        logged = self.model.logger.name_to_value
        return {
            "loss/critic": logged["train/critic_loss"],
            "loss/actor": logged["train/actor_loss"],
            "train/alpha": logged["train/ent_coef"],
        }

    def state_dict(self):
        model = self.model
        return {
            "policy": model.policy.state_dict(),
            "actor_optimizer": model.actor.optimizer.state_dict(),
            "critic_optimizer": model.critic.optimizer.state_dict(),
            "log_ent_coef": model.log_ent_coef.detach().clone(),
            "ent_coef_optimizer": model.ent_coef_optimizer.state_dict(),
            "n_updates": model._n_updates,
            "torch_rng": torch.get_rng_state(),  # SB3 samples actions from torch's global generator
        }

    def load_state_dict(self, state):
        model = self.model
        model.policy.load_state_dict(state["policy"])
        model.actor.optimizer.load_state_dict(state["actor_optimizer"])
        model.critic.optimizer.load_state_dict(state["critic_optimizer"])
        with torch.no_grad():
            model.log_ent_coef.copy_(state["log_ent_coef"])
        model.ent_coef_optimizer.load_state_dict(state["ent_coef_optimizer"])
        model._n_updates = state["n_updates"]
        torch.set_rng_state(state["torch_rng"])
