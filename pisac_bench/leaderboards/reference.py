"""The reference leaderboard: published tables and per-seed result files of other agents.

Inputs (a directory like the project's ``shared/reference/``):

- ``published_scores.json``: mean ± std at 100k and 500k env steps as printed in the PI-SAC, CURL and
  DrQ papers' tables (``reported`` entries without per-seed scores);
- ``drq_dmc_planet_bench.csv`` and ``drq_dmc_dreamer_bench.csv``: DrQ's per-seed evaluation returns
  (PlaNet action repeats; action repeat 2); ``step`` counts env steps;
- ``drqv2_curves/dmc_*.csv``: DrQ-v2's per-seed returns (action repeat 2); ``frame`` counts env steps.

Per-seed entries use each seed's evaluation at the milestone, or where the file's evaluation grid has
no point there, the nearest one before it (``evaluated_env_steps`` of each score, and the entry's
notes, say so). Only the 9 benchmark tasks are taken.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from pisac_bench.leaderboards.build import empty_leaderboard, scored_entry
from pisac_bench.tasks import MILESTONES_ENV_STEPS, TASKS

__all__ = ["AGENT_CODE", "build_reference", "drq_rows", "drqv2_rows", "task_name"]

#: Where each published agent's code is.
AGENT_CODE = {
    "PI-SAC": "https://github.com/google-research/pisac",
    "CURL": "https://github.com/MishaLaskin/curl",
    "DrQ": "https://github.com/denisyarats/drq",
    "DrQ-v2": "https://github.com/facebookresearch/drqv2",
    "SLAC": "https://github.com/alexlee-gk/slac",
}
#: Seeds behind a table's numbers, where the table's source says.
TABLE_SEEDS = {
    ("PI-SAC", "pisac-paper"): 10,
    ("CURL", "curl-icml"): 10,
    ("DrQ [K=2,M=2]", "drq-iclr"): 10,
    ("DrQ [K=1,M=1]", "drq-iclr"): 10,
}
#: Per-seed files: (key, file, agent name, citation, action repeats by task, columns).
PLANET_ACTION_REPEAT = {
    "cartpole-swingup": 8,
    "reacher-easy": 4,
    "cheetah-run": 4,
    "finger-spin": 2,
    "walker-walk": 2,
    "ball_in_cup-catch": 4,
}
PER_SEED_SOURCES = {
    "drq-planet-bench": "DrQ per-seed evaluation returns, PlaNet action repeats, 10 seeds: "
    "github.com/denisyarats/drq data/dmc_planet_bench.csv (MIT licence)",
    "drq-dreamer-bench": "DrQ per-seed evaluation returns, action repeat 2, 10 seeds: "
    "github.com/denisyarats/drq data/dmc_dreamer_bench.csv (MIT licence)",
    "drqv2-curves": "DrQ-v2 per-seed evaluation returns, action repeat 2: "
    "github.com/facebookresearch/drqv2 curves/dmc_*.csv (MIT licence)",
}
_ALIASES = {"cup_catch": "ball_in_cup-catch"}


def task_name(raw: str) -> str | None:
    """A file's task name (``ball_in_cup_catch``, ``cup_catch``) as a benchmark task, or None."""
    if raw in _ALIASES:
        return _ALIASES[raw]
    squashed = raw.replace("-", "").replace("_", "")
    for task in TASKS:
        if task.replace("-", "").replace("_", "") == squashed:
            return task
    return None


def _agent_code(name: str) -> str:
    for prefix, url in AGENT_CODE.items():
        if name == prefix or name.startswith(prefix + " "):
            return url
    return ""


def _reported(published: dict[str, Any]) -> list[dict[str, Any]]:
    entries = []
    for block in published["entries"]:
        agent, source = block["agent"], block["source"]
        for raw_task, score in block["scores"].items():
            entries.append(
                {
                    "agent": {"name": agent, "version": "", "source": _agent_code(agent)},
                    "task": raw_task,
                    "budget_env_steps": int(block["env_steps"]),
                    "scores": None,
                    "mean": score["mean"],
                    "std": score["std"],
                    "n_seeds": TABLE_SEEDS.get((agent, source)),
                    "provenance": {
                        "kind": "reported",
                        "source": source,
                        "citation": published["sources"][source],
                        "table": "Table 1",
                    },
                    "evaluation": {"episodes": None, "deterministic": None},
                }
            )
    return entries


def _per_seed(
    rows: list[tuple[str, str, int, float]],
    *,
    agent: str,
    source: str,
    action_repeat: dict[str, int] | int,
) -> list[dict[str, Any]]:
    """Entries from ``(task, seed, env_steps, return)`` rows of one file."""
    curves: dict[str, dict[str, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    for raw_task, seed, env_steps, value in rows:
        task = task_name(raw_task)
        if task is not None:
            curves[task][seed][env_steps] = value
    entries = []
    for task in sorted(curves):
        repeat = action_repeat if isinstance(action_repeat, int) else action_repeat[task]
        for budget in MILESTONES_ENV_STEPS:
            scores: list[dict[str, Any]] = []
            for seed in sorted(curves[task], key=lambda s: (len(s), s)):
                points = [s for s in curves[task][seed] if s <= budget]
                if not points or max(curves[task][seed]) < budget - 20_000:
                    continue  # this seed's curve stops before the milestone
                at = max(points)
                score: dict[str, Any] = {
                    "seed": int(seed) if seed.isdigit() else seed,
                    "score": curves[task][seed][at],
                }
                if at != budget:
                    score["evaluated_env_steps"] = at
                scores.append(score)
            if not scores:
                continue
            used = sorted({s.get("evaluated_env_steps", budget) for s in scores})
            notes = f"action repeat {repeat}."
            if used != [budget]:
                notes += (
                    f" The file has no evaluation at {budget} env steps: scores are those at "
                    f"{', '.join(map(str, used))} env steps, the nearest before it."
                )
            entries.append(
                scored_entry(
                    {"name": agent, "version": "", "source": _agent_code(agent)},
                    task,
                    budget,
                    scores,
                    {
                        "kind": "reported",
                        "source": source,
                        "citation": PER_SEED_SOURCES[source],
                        "table": PER_SEED_SOURCES[source].split(": ", 1)[1].split(" (")[0],
                        "notes": notes,
                    },
                    {"episodes": 10, "deterministic": True, "action_repeat": repeat},
                )
            )
    return entries


def drq_rows(path: Path) -> list[tuple[str, str, int, float]]:
    """``(task, seed, env_steps, return)`` rows of a DrQ per-seed file (``env``, ``step`` columns)."""
    with path.open(newline="") as handle:
        return [
            (r["env"], r["seed"], int(float(r["step"])), float(r["episode_reward"]))
            for r in csv.DictReader(handle)
        ]


def drqv2_rows(directory: Path) -> list[tuple[str, str, int, float]]:
    """``(task, seed, env_steps, return)`` rows of DrQ-v2's ``dmc_*.csv`` files (``frame`` counts env steps)."""
    rows: list[tuple[str, str, int, float]] = []
    for path in sorted(directory.glob("dmc_*.csv")):
        with path.open(newline="") as handle:
            rows.extend(
                (r["task"], r["seed"], int(float(r["frame"])), float(r["episode_reward"]))
                for r in csv.DictReader(handle)
            )
    return rows


def build_reference(reference_dir: str | Path) -> dict[str, Any]:
    """The reference leaderboard built from the files in ``reference_dir``."""
    root = Path(reference_dir)
    needed = [
        "published_scores.json",
        "drq_dmc_planet_bench.csv",
        "drq_dmc_dreamer_bench.csv",
        "drqv2_curves",
    ]
    missing = [name for name in needed if not (root / name).exists()]
    if missing:
        raise ValueError(f"{root} lacks {', '.join(missing)}: give the directory of the reference files")
    published = json.loads((root / "published_scores.json").read_text())
    data = empty_leaderboard(
        "Reference entries: published tables (mean ± std as printed) and per-seed result files of "
        "other agents, each with its source. Two 'State SAC' sets are in circulation: CURL's "
        "('State SAC', curl-icml) and DrQ's ('SAC State', drq-iclr)."
    )
    data["sources"] = {**published["sources"], **PER_SEED_SOURCES}
    entries = _reported(published)
    entries += _per_seed(
        drq_rows(root / "drq_dmc_planet_bench.csv"),
        agent="DrQ",
        source="drq-planet-bench",
        action_repeat=PLANET_ACTION_REPEAT,
    )
    entries += _per_seed(
        drq_rows(root / "drq_dmc_dreamer_bench.csv"),
        agent="DrQ",
        source="drq-dreamer-bench",
        action_repeat=2,
    )
    entries += _per_seed(
        drqv2_rows(root / "drqv2_curves"), agent="DrQ-v2", source="drqv2-curves", action_repeat=2
    )
    data["entries"] = entries
    return data
