"""Your own training loop with the protocol's envs and evaluation: a linear policy trained by random
search on N vectorised envs (async: one process each), recorded as a normal pisac-bench run record.

    python docs/examples/own_loop.py --task cartpole-swingup --seed 0 --num-envs 2 --root runs
    pisac-bench report runs     # then leaderboard build runs -o board.json, once at 100k env steps
"""

import argparse

import gymnasium as gym
import numpy as np

from pisac_bench.own_loop import OwnLoopRun


class RandomSearchPolicy:
    """Linear policy; each episode tries a perturbation and keeps it if it returned more."""

    def __init__(self, obs_dim: int, action_dim: int, seed: int, scale: float = 0.1):
        self.rng, self.scale = np.random.default_rng(seed), scale
        self.weights = np.zeros((action_dim, obs_dim))
        self.trial, self.best_return = self.weights, -np.inf

    def act(self, obs: np.ndarray, explore: bool = False) -> np.ndarray:
        weights = self.trial if explore else self.weights
        return np.tanh(obs @ weights.T).astype(np.float32)

    def end_episode(self, episode_return: float) -> None:
        if episode_return > self.best_return:
            self.weights, self.best_return = self.trial, episode_return
        self.trial = self.weights + self.scale * self.rng.normal(size=self.weights.shape)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    defaults = dict(task="cartpole-swingup", seed=0, num_envs=2, env_steps=100_000, root="runs")
    for name, default in {**defaults, "vectorization": "async"}.items():
        parser.add_argument("--" + name.replace("_", "-"), default=default, type=type(default))
    args = parser.parse_args()
    settings = {"num_envs": args.num_envs, "updates": "one policy change per episode"}
    with OwnLoopRun(
        "random-search",
        args.task,
        seed=args.seed,
        root=args.root,
        obs="states",
        code="docs/examples/own_loop.py (pisac-bench's example)",
        budget_env_steps=args.env_steps,
        settings=settings,
    ) as run:
        vector = gym.vector.AsyncVectorEnv if args.vectorization == "async" else gym.vector.SyncVectorEnv
        envs = vector(run.env_fns(args.num_envs), autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
        space, actions_space = envs.single_observation_space, envs.single_action_space
        policy = RandomSearchPolicy(space.shape[0], actions_space.shape[0], args.seed)
        obs, _ = envs.reset()
        env_steps = agent_steps = updates = 0
        returns = np.zeros(args.num_envs)
        run.evaluate(policy, env_steps=0, agent_steps=0, updates=0)
        while env_steps < args.env_steps:
            actions = np.stack([policy.act(o, explore=True) for o in obs])
            obs, rewards, terminated, truncated, _ = envs.step(actions)
            returns += rewards
            agent_steps += args.num_envs
            env_steps += args.num_envs * run.action_repeat
            if (terminated | truncated).all():  # every episode is 1000 env steps: they end together
                policy.end_episode(float(returns.mean()))
                updates, returns[:] = updates + 1, 0.0
                counts = {"env_steps": env_steps, "agent_steps": agent_steps, "updates": updates}
                run.log_metrics({"train/episode_return": policy.best_return}, **counts)
            if run.is_due(env_steps):
                run.evaluate(policy, env_steps=env_steps, agent_steps=agent_steps, updates=updates)
        envs.close()


if __name__ == "__main__":
    main()
