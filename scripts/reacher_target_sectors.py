"""Which reacher-easy evaluation episodes a run fails, by where the episode's target starts.

    python scripts/reacher_target_sectors.py RUN_DIR [RUN_DIR ...] [--from-env-steps N]
        [--to-env-steps N] [--sectors 8] [--fail-below 100]

A reacher-easy episode scores either near 1000 (the finger reaches the target and stays) or near 0
(it never does), so a run's evaluation mean says how many of its 10 episodes failed, not how
badly. This asks which. For every evaluation episode of each run (its evals.json) between the two
env-step bounds, it resets the protocol's reacher-easy env with the episode's seed
(``eval_episode_seed(seed, i, k)`` for episode ``k`` of the ``i``-th evaluation, as the harness
does), reads the target's and the finger's start from the physics (states only: the starts are the
same from pixels), and prints, per sector of the target's angle around the arm's base (degrees,
counter-clockwise from the +x axis: 0 is the right of the camera's image, 90 the top), how many
episodes there were and how many scored below ``--fail-below``; then the same by the angle from
the finger's start to the target, and by the target's distance from the base.

Exit status 2, with a message, for a run that is not of reacher-easy or holds no evaluations.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.seeding import eval_episode_seed
from pisac_bench.tasks import DEFAULT_PROTOCOL
from pisac_bench.wrappers import make_env

TASK = "reacher-easy"


def episode_starts(run_dir: Path, from_env_steps: int, to_env_steps: int) -> np.ndarray:
    """Rows ``(episodes, 4)``: return, target angle, finger-to-target angle (degrees), target radius.

    Raises:
        ValueError: the run is not of reacher-easy, or has no evaluations in the range.
    """
    record = RunRecord(run_dir)  # its readers check every evals.json entry
    config = record.config()["config"]
    if config["task"] != TASK:
        raise ValueError(f"{run_dir} is a run of {config['task']}, not {TASK}")
    evals = record.evals()
    env = make_env(TASK, obs="states", protocol=config.get("protocol") or DEFAULT_PROTOCOL)
    physics = env.unwrapped.physics  # type: ignore[attr-defined]
    rows = []
    try:
        for index, entry in enumerate(evals):  # the i-th entry is the i-th evaluation
            if not from_env_steps <= entry["env_steps"] <= to_env_steps:
                continue
            for k, episode_return in enumerate(entry["returns"]):
                env.reset(seed=eval_episode_seed(int(config["seed"]), index, k))
                target = physics.named.data.geom_xpos["target"][:2]
                finger = physics.named.data.geom_xpos["finger"][:2]
                target_deg = float(np.degrees(np.arctan2(target[1], target[0])))
                finger_deg = float(np.degrees(np.arctan2(finger[1], finger[0])))
                turn_deg = (target_deg - finger_deg + 180.0) % 360.0 - 180.0
                rows.append((episode_return, target_deg, turn_deg, float(np.linalg.norm(target))))
    finally:
        env.close()
    if not rows:
        raise ValueError(
            f"{run_dir} has no evaluations between {from_env_steps} and {to_env_steps} env steps"
        )
    return np.asarray(rows, dtype=np.float64)


def sector_counts(
    values: np.ndarray, failed: np.ndarray, edges: np.ndarray
) -> list[tuple[float, int, int]]:
    """Per bin ``[edges[j], edges[j+1])``: ``(edges[j], episodes, failed episodes)``.

    Example:
        >>> sector_counts(np.array([10.0, 100.0, 170.0]), np.array([False, True, True]), np.array([0.0, 90.0, 180.0]))
        [(0.0, 1, 0), (90.0, 2, 2)]
    """
    out = []
    for low, high in zip(edges[:-1], edges[1:], strict=True):
        inside = (values >= low) & (values < high)
        out.append((float(low), int(inside.sum()), int((inside & failed).sum())))
    return out


def _line(label: str, counts: list[tuple[float, int, int]]) -> str:
    cells = [f"{low:g}: {bad}/{n}" for low, n, bad in counts]
    return f"  {label}: " + ", ".join(cells)


def main(argv: list[str] | None = None) -> int:
    """The command; 0 on success, 2 on a run it cannot read."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories of reacher-easy")
    parser.add_argument("--from-env-steps", type=int, default=0)
    parser.add_argument("--to-env-steps", type=int, default=10**9)
    parser.add_argument("--sectors", type=int, default=8, help="angle sectors (default 8: 45 degrees)")
    parser.add_argument("--fail-below", type=float, default=100.0, help="a failed episode's return")
    args = parser.parse_intermixed_args(argv)
    angle_edges = np.linspace(-180.0, 180.0, args.sectors + 1)
    radius_edges = np.array([0.0, 0.1, 0.15, 0.2 + 1e-9])
    for run_dir in args.runs:
        try:
            rows = episode_starts(run_dir, args.from_env_steps, args.to_env_steps)
        except (OSError, ValueError, KeyError) as err:
            print(f"error: {run_dir}: {err}", file=sys.stderr)
            return 2
        failed = rows[:, 0] < args.fail_below
        print(f"{run_dir}: {len(rows)} episodes, {int(failed.sum())} below {args.fail_below:g}")
        print(_line("target angle (deg)", sector_counts(rows[:, 1], failed, angle_edges)))
        print(_line("finger-to-target angle (deg)", sector_counts(rows[:, 2], failed, angle_edges)))
        print(_line("target radius (m)", sector_counts(rows[:, 3], failed, radius_edges)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
