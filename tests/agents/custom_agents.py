"""Agents written outside the package, as a user would: one that works and broken ones."""

import hashlib

import numpy as np
import torch

from pisac_bench.agents import Agent


class RandomStateAgent(Agent):
    """Uniform random actions; counts its updates."""

    obs_kind = "states"
    window_agent_steps = 3

    def __init__(self, observation_space, action_space, *, seed=0, device=None, batch_size=8):
        self.batch_size = batch_size
        self.obs_shape = observation_space.shape
        self.action_shape = action_space.shape
        self.rng = np.random.default_rng(seed)
        self.updates = 0
        self.seen_windows = []

    def act(self, obs, *, explore):
        assert obs.shape == self.obs_shape and obs.dtype == np.float32
        if not explore:
            return np.zeros(self.action_shape, dtype=np.float32)
        return self.rng.uniform(-1, 1, self.action_shape).astype(np.float32)

    def update(self, batch):
        self.updates += 1
        self.seen_windows.append(tuple(batch.obs.shape))
        return {"train/updates": float(self.updates)}

    def state_dict(self):
        return {"updates": self.updates, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state):
        self.updates = state["updates"]
        self.rng.bit_generator.state = state["rng"]


class WrongShapeAgent(RandomStateAgent):
    def act(self, obs, *, explore):
        return np.zeros(3, dtype=np.float32)


class NaNActionAgent(RandomStateAgent):
    def act(self, obs, *, explore):
        return np.full(self.action_shape, np.nan, dtype=np.float32)


class RaisingAgent(RandomStateAgent):
    def update(self, batch):
        raise KeyError("no such tensor 'next_obs'")


class NaNLossAgent(RandomStateAgent):
    def update(self, batch):
        return {"loss/critic": float("nan")}


class UnsaveableStateAgent(RandomStateAgent):
    def state_dict(self):
        return {**super().state_dict(), "schedule": lambda step: 0.99**step}


class GeneratorStateAgent(RandomStateAgent):
    """Saves (the generator pickles), but a checkpoint loads with weights_only=True."""

    def state_dict(self):
        return {**super().state_dict(), "generator": self.rng}


class RaisingStateAgent(RandomStateAgent):
    def state_dict(self):
        raise KeyError("actor")


class ListStateAgent(RandomStateAgent):
    def state_dict(self):
        return [self.updates]


class MissingMethods:
    def act(self, obs, *, explore):
        return obs


class Abstract(Agent):
    def act(self, obs, *, explore):
        return obs


not_a_class = 42


class CountingPretrainAgent(RandomStateAgent):
    """Counts the harness's calls: updates, pre-training steps, and when they happened."""

    window_agent_steps = 2

    def __init__(self, observation_space, action_space, *, seed=0, device=None, batch_size=8):
        super().__init__(
            observation_space, action_space, seed=seed, device=device, batch_size=batch_size
        )
        self.pretrained = 0
        self.pretrain_digest = ""
        self.acts = 0

    def act(self, obs, *, explore):
        self.acts += int(explore)
        return super().act(obs, explore=explore)

    def pretrain_updates(self, task):
        return 7

    def pretrain_update(self, batch):
        assert self.updates == 0, "pre-training comes before the updates"
        self.pretrained += 1
        # A digest of every pre-training batch, in order: the agent's state depends on them as a
        # real agent's weights do, so a stop and resume inside the pre-training must draw the same.
        seen = np.ascontiguousarray(np.asarray(batch.obs)).tobytes()
        self.pretrain_digest = hashlib.sha256(self.pretrain_digest.encode() + seen).hexdigest()
        return {"ceb/steps": float(self.pretrained)}

    def state_dict(self):
        return {**super().state_dict(), "pretrained": self.pretrained, "digest": self.pretrain_digest}

    def load_state_dict(self, state):
        super().load_state_dict(state)
        self.pretrained, self.pretrain_digest = state["pretrained"], state["digest"]


class NaNAfterAgent(RandomStateAgent):
    """Acts fine, then its loss turns NaN after 20 updates."""

    def update(self, batch):
        self.updates += 1
        return {"loss/critic": float("nan") if self.updates > 20 else 1.0}


class StrictConstructorAgent(RandomStateAgent):
    """Takes exactly the contract's constructor arguments; the device must be a name."""

    def __init__(self, observation_space, action_space, *, seed, device):
        assert isinstance(device, str) and device, f"device must be a device name, got {device!r}"
        super().__init__(observation_space, action_space, seed=seed, device=device)


class BrokenConstructorAgent(RandomStateAgent):
    """Its constructor fails with an error of its own (not a bad option)."""

    def __init__(self, observation_space, action_space, *, seed, device):
        raise RuntimeError("out of GPU memory")


class ThreadCountingAgent(RandomStateAgent):
    """Records torch's thread count at each act, by mode, in the class's ``seen``."""

    seen: dict = {}

    def act(self, obs, *, explore):
        import torch

        mode = "explore" if explore else "evaluate"
        ThreadCountingAgent.seen.setdefault(mode, set()).add(torch.get_num_threads())
        return super().act(obs, explore=explore)


class HostReadingAgent(RandomStateAgent):
    """A working agent whose update does what a GPU pays for: a loss read with ``.item()`` and a
    tensor made on the default device (the lines the device audit must name are marked)."""

    def update(self, batch):
        self.updates += 1
        obs = batch.obs.float()
        scale = torch.ones(obs.shape[-1])  # device audit: default device
        loss = (obs * scale).square().mean()
        return {"loss/critic": loss.item()}  # device audit: host read


class ContextRecordingAgent(CountingPretrainAgent):
    """Logs what the run context says at each call: (call, phase, env_steps, agent_steps,
    training_agent_steps, updates, pretrain_updates); ``instances`` holds every one built."""

    instances = []

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.log = []
        self.bound = []
        self.instances.append(self)

    def bind_run_context(self, context):
        super().bind_run_context(context)
        self.bound.append(context)

    def _note(self, call):
        c = self.run_context
        self.log.append(
            (
                call,
                c.phase,
                c.env_steps,
                c.agent_steps,
                c.training_agent_steps,
                c.updates,
                c.pretrain_updates,
            )
        )

    def act(self, obs, *, explore):
        self._note("act" if explore else "eval_act")
        return super().act(obs, explore=explore)

    def update(self, batch):
        self._note("update")
        return super().update(batch)

    def pretrain_update(self, batch):
        self._note("pretrain_update")
        return super().pretrain_update(batch)


class RaisingBindAgent(RandomStateAgent):
    def bind_run_context(self, context):
        raise RuntimeError("this agent wants a GPU context")
