"""Episode returns of a policy that never acts: the score of an agent that has learned nothing yet.

    python scripts/zero_action_returns.py TASK [--episodes N] [--seed S]

An untrained or high-temperature actor's deterministic action is near zero, and on some tasks zero
actions still score: on ball_in_cup-catch an episode whose ball starts above the cup falls into it
and scores near 1000, the others 0. This prints, for the protocol's environment of TASK (its action
repeat; states observed, the returns are the same as from pixels), the sorted returns of ``N``
episodes with every action 0: the first 10 in order, how many score at least 900 and how many
0, and the returns that are not 0.

Episode ``k`` starts as episode ``k`` of the first evaluation of a run with seed ``S``
(``eval_episode_seed(S, 0, k)``), so the first 10 are the initial states on which that run's
untrained actor was evaluated at 0 env steps. Exit status 2, with a message, for an unknown task.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from pisac_bench.harness.evaluation.baselines import zero_action_returns
from pisac_bench.tasks import get_task


def main(argv: list[str] | None = None) -> int:
    """The command; 0 on success, 2 on an unknown task."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("task", help="a benchmark task, e.g. ball_in_cup-catch")
    parser.add_argument("--episodes", type=int, default=200, help="episodes (default 200)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
    args = parser.parse_args(argv)
    try:
        get_task(args.task)
        returns = zero_action_returns(args.task, args.episodes, args.seed)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    scores = np.array(returns)
    print(
        f"{args.task}, {len(scores)} episodes of zero actions (a seed-{args.seed} run's first-evaluation seeds):"
    )
    print("  the first 10: " + " ".join(f"{r:.1f}" for r in scores[:10]))
    print(
        f"  at least 900: {int((scores >= 900).sum())}; 0: {int((scores == 0).sum())}; mean {scores.mean():.1f}"
    )
    print("  the others, sorted: " + " ".join(f"{r:.0f}" for r in np.sort(scores[scores != 0])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
