"""A complete agent of your own: DDPG from states, in under 100 lines.

Run it through pisac-bench's contract check:

    PYTHONPATH=docs/examples pisac-bench check-agent ddpg_agent:DDPGAgent --task cartpole-swingup
"""

import copy

import numpy as np
import torch
from torch import nn

from pisac_bench.agents import Agent


def mlp(inputs: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(inputs, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, outputs)
    )


class DDPGAgent(Agent):
    """Deterministic policy, one critic, Gaussian exploration noise."""

    obs_kind = "states"  # flattened dm_control states; "pixels" gives (9, 84, 84) uint8 stacks
    window_agent_steps = 2  # one transition (s, a, r, s') per sampled window

    def __init__(
        self, observation_space, action_space, *, seed=0, device=None, batch_size=256, noise=0.2
    ):
        torch.manual_seed(seed)
        self.batch_size, self.noise, self.gamma, self.tau = batch_size, noise, 0.99, 0.005
        state_dim, action_dim = observation_space.shape[0], action_space.shape[0]
        self.actor = nn.Sequential(mlp(state_dim, action_dim), nn.Tanh())
        self.critic = mlp(state_dim + action_dim, 1)
        self.target_actor, self.target_critic = copy.deepcopy(self.actor), copy.deepcopy(self.critic)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=3e-4)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=3e-4)
        self.rng = np.random.default_rng(seed)

    @torch.no_grad()
    def act(self, obs, *, explore):
        action = self.actor(torch.as_tensor(obs, dtype=torch.float32)[None])[0].numpy()
        if explore:
            action = action + self.noise * self.rng.standard_normal(action.shape)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def update(self, batch):
        s, s_next = batch.obs[:, 0], batch.obs[:, 1]
        a, r, d = batch.actions[:, 0], batch.rewards[:, 0], batch.discounts[:, 0]
        with torch.no_grad():
            q_next = self.target_critic(torch.cat([s_next, self.target_actor(s_next)], -1))[:, 0]
            target = r + self.gamma * d * q_next  # d = 1 through the time limit
        critic_loss = (self.critic(torch.cat([s, a], -1))[:, 0] - target).pow(2).mean()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        actor_loss = -self.critic(torch.cat([s, self.actor(s)], -1)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        with torch.no_grad():
            for net, target_net in ((self.actor, self.target_actor), (self.critic, self.target_critic)):
                for p, tp in zip(net.parameters(), target_net.parameters(), strict=True):
                    tp.lerp_(p, self.tau)
        return {"loss/critic": critic_loss.detach(), "loss/actor": actor_loss.detach()}

    def state_dict(self):
        nets = ("actor", "critic", "target_actor", "target_critic", "actor_opt", "critic_opt")
        state = {name: getattr(self, name).state_dict() for name in nets}
        state["rng"] = self.rng.bit_generator.state
        return state

    def load_state_dict(self, state):
        for name, value in state.items():
            if name == "rng":
                self.rng.bit_generator.state = value
            else:
                getattr(self, name).load_state_dict(value)
