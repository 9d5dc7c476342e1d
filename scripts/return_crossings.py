"""When each curve first reaches a return: in env steps, and in the gradient updates made by then.

    python scripts/return_crossings.py --return 700 RUN_DIR [RUN_DIR ...] \
        [--curves CSV --name NAME --where COL=VALUE --env-steps-col COL --return-col COL \
         --seed-col COL --action-repeat N --seed-agent-steps N --updates-per-agent-step R]

A run record (``RUN_DIR``) gives its evaluations and, with each, the updates it had made
(``evals.json``; CEB pre-training steps are not counted). A long CSV of per-seed curves from
elsewhere (``--curves``, e.g. DrQ's ``data/dmc_planet_bench.csv`` of github.com/denisyarats/drq or
DrQ-v2's ``curves/dmc_cartpole_swingup.csv`` of github.com/facebookresearch/drqv2) gives env
steps and returns only, so its updates follow from its training rule, given by hand:
``max(0, env_steps / action_repeat - seed_agent_steps) * updates_per_agent_step``. Several
returns at one point of a curve (one per episode) are averaged. An evaluation grid is coarse, so
the crossing lies between the printed point and the one before it (also printed).

Prints one Markdown table: curve, seed, the first point at or above the return (env steps and
updates), and the point before it.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

#: (env_steps, updates, mean return) of one evaluation point.
Point = tuple[int, float, float]


def first_at_or_above(points: list[Point], threshold: float) -> tuple[Point | None, Point | None]:
    """The first point whose return is at least ``threshold``, and the point before it.

    >>> first_at_or_above([(0, 0, 10.0), (1000, 0, 690.0), (2000, 500, 701.0)], 700)
    ((2000, 500, 701.0), (1000, 0, 690.0))
    >>> first_at_or_above([(0, 0, 10.0)], 700)
    (None, (0, 0, 10.0))
    """
    before = None
    for point in sorted(points):
        if point[2] >= threshold:
            return point, before
        before = point
    return None, before


def record_points(run_dir: Path) -> list[Point]:
    """The evaluations of a run record: env steps, updates by then, mean return."""
    evals = json.loads((run_dir / "evals.json").read_text())
    return [(e["env_steps"], e["updates"], sum(e["returns"]) / len(e["returns"])) for e in evals]


def csv_points(args: argparse.Namespace) -> dict[str, list[Point]]:
    """Per seed, the points of ``--curves``, with updates from the curve's training rule.

    Raises ValueError on a malformed ``--where``, a missing column or no matching row.
    """
    malformed = [pair for pair in args.where if "=" not in pair]
    if malformed:
        raise ValueError(f"--where takes COL=VALUE, not {malformed[0]!r}")
    wanted = dict(pair.split("=", 1) for pair in args.where)
    returns: dict[str, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    with open(args.curves, newline="") as f:
        reader = csv.DictReader(f)
        columns = [args.env_steps_col, args.return_col, args.seed_col, *wanted]
        missing = [c for c in columns if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(
                f"{args.curves} has no column {missing[0]!r} (its columns: "
                f"{', '.join(reader.fieldnames or [])}); name yours with --env-steps-col, "
                "--return-col, --seed-col"
            )
        for row in reader:
            if all(row.get(k) == v for k, v in wanted.items()):
                env_steps = int(float(row[args.env_steps_col]))
                returns[row[args.seed_col]][env_steps].append(float(row[args.return_col]))
    if not returns:
        raise ValueError(f"no row of {args.curves} matches {args.where}")

    rule = (args.action_repeat, args.seed_agent_steps, args.updates_per_agent_step)
    return {
        seed: [(e, updates_by(e, *rule), sum(r) / len(r)) for e, r in by_step.items()]
        for seed, by_step in returns.items()
    }


def updates_by(
    env_steps: int, action_repeat: int, seed_agent_steps: int, updates_per_agent_step: float
) -> float:
    """Gradient updates made by ``env_steps`` under a rule of one update rate after a seeding.

    DrQ-v2 (action repeat 2, seeding 4000 frames, an update every second agent step) at 80k:

    >>> updates_by(80_000, 2, 2000, 0.5)
    19000.0
    >>> updates_by(2_000, 2, 2000, 0.5)
    0.0
    """
    return max(0.0, env_steps / action_repeat - seed_agent_steps) * updates_per_agent_step


def _cell(point: Point | None) -> str:
    return "-" if point is None else f"{point[0]:,} env steps, {point[1]:,.0f} updates ({point[2]:.1f})"


def main(argv: list[str] | None = None) -> int:
    """The command; 0 on success, 2 on a directory without evaluations or a CSV it cannot read."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="*", type=Path)
    parser.add_argument("--return", dest="threshold", type=float, required=True)
    parser.add_argument("--curves", help="a long CSV of per-seed evaluation curves")
    parser.add_argument("--name", default="curves", help="the CSV's name in the table")
    parser.add_argument("--where", nargs="*", default=[], help="COL=VALUE filters on the CSV's rows")
    parser.add_argument("--env-steps-col", default="step")
    parser.add_argument("--return-col", default="episode_reward")
    parser.add_argument("--seed-col", default="seed")
    parser.add_argument("--action-repeat", type=int, default=1)
    parser.add_argument("--seed-agent-steps", type=int, default=0)
    parser.add_argument("--updates-per-agent-step", type=float, default=1.0)
    args = parser.parse_args(argv)

    curves: list[tuple[str, str, list[Point]]] = []
    for run_dir in args.run_dirs:
        if not (run_dir / "evals.json").exists():
            print(
                f"return_crossings: {run_dir} has no evals.json (is it a run directory?)",
                file=sys.stderr,
            )
            return 2
        curves.append((str(run_dir), "-", record_points(run_dir)))
    if args.curves:
        try:
            by_seed = csv_points(args)
        except (OSError, ValueError) as error:
            print(f"return_crossings: {error}", file=sys.stderr)
            return 2
        for seed in sorted(by_seed, key=lambda s: (not s.isdigit(), int(s) if s.isdigit() else 0, s)):
            points = by_seed[seed]
            curves.append((args.name, seed, points))
    print(f"| curve | seed | first at or above {args.threshold:g} | the point before |")
    print("| --- | --- | --- | --- |")
    for name, seed, points in curves:
        reached, before = first_at_or_above(points, args.threshold)
        print(f"| {name} | {seed} | {_cell(reached)} | {_cell(before)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
