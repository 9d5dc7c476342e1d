"""Loading and validating leaderboard files: the JSON Schema, then consistency checks.

Every problem is a :class:`LeaderboardProblem` with a JSON path (``$.entries[3].mean``) and a reason.
Consistency checks, beyond the schema:

- tasks are benchmark tasks, budgets are milestones (100k, 500k env steps);
- with per-seed scores: ``n_seeds`` is their number, seeds are distinct, ``mean`` is their mean and
  ``std`` their sample standard deviation (ddof=1; null with one seed);
- measured entries carry per-seed scores, the file's protocol hash, one run per seed, and the
  protocol's evaluation (10 deterministic episodes);
- imported entries (runs made elsewhere, ``pisac-bench import``) state their source, code,
  hardware and protocol statement (the schema refuses one without) and one run per seed;
- reported entries name a source of the file's ``sources``;
- no two entries share agent name and version, source, task and budget.

Example:
    >>> problems = validate_data({"schema_version": "1.0", "benchmark": "pisac-bench"})
    >>> print(problems[0])
    $: 'protocol' is a required property
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from pisac_bench.tasks import (
    MAX_REWARD_PER_ENV_STEP,
    MILESTONES_ENV_STEPS,
    TASKS,
    WRAPPER_SETTINGS,
    get_task,
    max_episode_return,
)

__all__ = [
    "MAX_FILE_BYTES",
    "SCHEMA_VERSION",
    "LeaderboardInvalid",
    "LeaderboardProblem",
    "entry_key",
    "json_path",
    "load_leaderboard",
    "schema",
    "validate_data",
]

SCHEMA_VERSION = "1.0"
#: Leaderboard files larger than this are refused before parsing.
MAX_FILE_BYTES = 32 * 1024 * 1024
#: Tolerance of the mean and std checks (absolute, in return units).
TOLERANCE = 1e-6


@dataclass(frozen=True)
class LeaderboardProblem:
    """One problem of a leaderboard file: where (a JSON path) and why."""

    path: str
    reason: str

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


class LeaderboardInvalid(ValueError):
    """A leaderboard file failed validation; ``problems`` lists every problem found."""

    def __init__(self, source: str, problems: list[LeaderboardProblem]) -> None:
        self.source, self.problems = source, problems
        lines = "\n".join(f"  {p}" for p in problems[:50])
        more = f"\n  ... and {len(problems) - 50} more" if len(problems) > 50 else ""
        super().__init__(
            f"{source} is not a valid leaderboard ({len(problems)} problem"
            f"{'' if len(problems) == 1 else 's'}):\n{lines}{more}"
        )


def json_path(parts: Any) -> str:
    """``["entries", 3, "mean"]`` -> ``$.entries[3].mean``."""
    out = "$"
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else f".{part}"
    return out


@cache
def schema() -> dict[str, Any]:
    """The shipped JSON Schema of leaderboard files, version :data:`SCHEMA_VERSION`."""
    text = (
        resources.files("pisac_bench.leaderboards")
        .joinpath(f"schema/leaderboard-{SCHEMA_VERSION}.schema.json")
        .read_text()
    )
    return json.loads(text)


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows (NaN and Infinity are not JSON)")


#: Nesting deeper than this is no leaderboard (the schema's is 5).
MAX_DEPTH = 32


def _depth(data: Any) -> int:
    """How deeply ``data`` nests lists and objects (iteratively, so any depth is measured)."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, (dict, list)):
            deepest = max(deepest, depth)
            items = value.values() if isinstance(value, dict) else value
            stack.extend((item, depth + 1) for item in items)
    return deepest


def _parse(text: str, source: str) -> Any:
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except RecursionError:
        raise LeaderboardInvalid(
            source,
            [LeaderboardProblem("$", f"nested too deeply (leaderboards nest at most {MAX_DEPTH})")],
        ) from None
    except json.JSONDecodeError as error:
        ends = text.rstrip()
        truncated = error.pos >= len(ends) or (ends[:1] in "{[" and not ends.endswith(("}", "]")))
        hint = " (the file ends before its JSON does: truncated?)" if truncated else ""
        raise LeaderboardInvalid(
            source,
            [
                LeaderboardProblem(
                    "$", f"not valid JSON: {error.msg} at line {error.lineno} column {error.colno}{hint}"
                )
            ],
        ) from None
    except ValueError as error:
        raise LeaderboardInvalid(source, [LeaderboardProblem("$", str(error))]) from None
    depth = _depth(data)
    if depth > MAX_DEPTH:
        raise LeaderboardInvalid(
            source,
            [
                LeaderboardProblem(
                    "$", f"nested {depth} levels deep; leaderboards nest at most {MAX_DEPTH}"
                )
            ],
        )
    return data


def _discriminating(error: Any) -> bool:
    """An error that rules a oneOf branch out: the wrong type, or another provenance kind."""
    return error.validator in ("type", "const") and list(error.relative_path) in ([], ["kind"])


def _one_of_problems(error: Any) -> list[LeaderboardProblem]:
    """The errors of the oneOf branch the instance was meant for (its type, its ``kind``)."""
    branches: dict[Any, list[Any]] = defaultdict(list)
    for sub in error.context:
        branches[sub.relative_schema_path[0]].append(sub)
    viable = [errs for errs in branches.values() if not any(_discriminating(e) for e in errs)]
    if len(viable) == 1:
        return [p for sub in viable[0] for p in _problems_of(sub)]
    instance = error.instance
    if isinstance(instance, dict) and "kind" in instance:
        kinds = sorted(
            str(e.validator_value) for errs in branches.values() for e in errs if e.validator == "const"
        )
        return [
            LeaderboardProblem(
                json_path([*error.absolute_path, "kind"]),
                f"{instance['kind']!r} is not one of {kinds}",
            )
        ]
    types = sorted(
        {str(e.validator_value) for errs in branches.values() for e in errs if e.validator == "type"}
    )
    return [
        LeaderboardProblem(
            json_path(error.absolute_path), f"{instance!r} is not of type {' or '.join(types)}"
        )
    ]


#: Why a score lies in [0, 1000], for the schema's bound.
_RETURN_BOUND = (
    f"an episode returns between 0 and {WRAPPER_SETTINGS['episode_env_steps']} "
    f"({WRAPPER_SETTINGS['episode_env_steps']} env steps x a reward in [0, {MAX_REWARD_PER_ENV_STEP:g}])"
)


def _problems_of(error: Any) -> list[LeaderboardProblem]:
    if error.validator == "oneOf" and error.context:
        return _one_of_problems(error)
    message = error.message
    if error.validator in ("minimum", "maximum") and error.schema.get("description", "").startswith(
        "An episode return"
    ):
        message += f": {_RETURN_BOUND}"
    return [LeaderboardProblem(json_path(error.absolute_path), message)]


def _schema_problems(data: Any) -> list[LeaderboardProblem]:
    from jsonschema import Draft202012Validator

    validator = Draft202012Validator(schema())
    problems = []
    for error in sorted(validator.iter_errors(data), key=lambda e: list(map(str, e.absolute_path))):
        problems.extend(_problems_of(error))
    return problems


def entry_key(entry: dict[str, Any]) -> tuple[Any, ...]:
    """What makes an entry unique: agent name and version, source, task, budget."""
    provenance = entry.get("provenance", {})
    kind = provenance.get("kind")
    if kind == "reported":
        source = provenance.get("source", "measured")
    elif kind == "imported":
        source = f"imported: {provenance.get('source')}"
    else:
        source = "measured"
    agent = entry.get("agent", {})
    return (
        agent.get("name"),
        agent.get("version"),
        source,
        entry.get("task"),
        entry.get("budget_env_steps"),
    )


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= TOLERANCE * max(1.0, abs(b))


Problem = Callable[[str, str], None]


def _range_problems(entry: dict[str, Any], problem: Problem) -> None:
    """The std within the task's returns (the schema bounds each score and mean by [0, 1000])."""
    top = max_episode_return(entry["task"])
    if entry["std"] is not None and entry["std"] > top:
        problem("std", f"{entry['std']} is larger than the largest return {top:g}")


def _score_problems(entry: dict[str, Any], problem: Problem) -> None:
    """Per-seed scores against ``n_seeds``, the mean and the std."""
    scores = entry["scores"]
    values = np.array([s["score"] for s in scores], dtype=float)
    seeds = [s["seed"] for s in scores]
    if entry["n_seeds"] != len(scores):
        problem("n_seeds", f"is {entry['n_seeds']} but there are {len(scores)} per-seed scores")
    if len(set(map(str, seeds))) != len(seeds):
        problem("scores", f"seeds repeat: {seeds}")
    mean = float(values.mean())
    if not _close(entry["mean"], mean):
        problem("mean", f"is {entry['mean']} but the per-seed scores' mean is {mean!r}")
    if len(values) > 1:
        std = float(values.std(ddof=1))
        if entry["std"] is None or not _close(entry["std"], std):
            problem("std", f"is {entry['std']} but the per-seed scores' sample std (ddof=1) is {std!r}")
    elif entry["std"] is not None:
        problem("std", "must be null with one seed (the sample std is undefined)")


def _measured_problems(entry: dict[str, Any], data: dict[str, Any], problem: Problem) -> None:
    """A measured entry: per-seed scores, the file's protocol, its runs, the protocol's evaluation."""
    scores, provenance = entry["scores"], entry["provenance"]
    if scores is None:
        problem("scores", "measured entries need their per-seed scores")
    if provenance["protocol_hash"] != data["protocol"]["hash"]:
        problem(
            "provenance.protocol_hash",
            f"{provenance['protocol_hash']} is not the file's protocol {data['protocol']['hash']}: "
            "measured entries of different protocols cannot be mixed",
        )
    run_seeds = sorted(r["seed"] for r in provenance["runs"])
    if scores is not None and run_seeds != sorted(s["seed"] for s in scores):
        problem("provenance.runs", f"run seeds {run_seeds} are not the per-seed scores' seeds")
    evaluation = entry["evaluation"]
    if evaluation["episodes"] != WRAPPER_SETTINGS["eval_episodes"] or not evaluation["deterministic"]:
        problem(
            "evaluation",
            f"measured entries follow the protocol: {WRAPPER_SETTINGS['eval_episodes']} deterministic episodes",
        )


def _entry_problems(entry: dict[str, Any], at: str, data: dict[str, Any]) -> list[LeaderboardProblem]:
    problems = []

    def problem(field: str, reason: str) -> None:
        problems.append(LeaderboardProblem(f"{at}.{field}" if field else at, reason))

    task = entry["task"]
    if task not in TASKS:
        try:
            get_task(task)
        except ValueError as error:
            problem("task", str(error))
    if entry["budget_env_steps"] not in MILESTONES_ENV_STEPS:
        problem(
            "budget_env_steps",
            f"{entry['budget_env_steps']} is not a milestone; budgets are {list(MILESTONES_ENV_STEPS)} env steps",
        )
    _range_problems(entry, problem)
    if entry["scores"] is not None:
        _score_problems(entry, problem)
    provenance = entry["provenance"]
    if provenance["kind"] == "measured":
        _measured_problems(entry, data, problem)
    elif provenance["kind"] == "imported":
        run_seeds = sorted(r["seed"] for r in provenance["runs"])
        if entry["scores"] is None or run_seeds != sorted(s["seed"] for s in entry["scores"]):
            problem("provenance.runs", f"run seeds {run_seeds} are not the per-seed scores' seeds")
    elif provenance["source"] not in data.get("sources", {}):
        problem("provenance.source", f"{provenance['source']!r} is not a key of $.sources")
    return problems


def validate_data(data: Any) -> list[LeaderboardProblem]:
    """Every problem of a parsed leaderboard (schema first; consistency if the schema holds)."""
    problems = _schema_problems(data)
    if problems:
        return problems
    seen: dict[tuple[Any, ...], int] = {}
    for i, entry in enumerate(data["entries"]):
        at = f"$.entries[{i}]"
        problems.extend(_entry_problems(entry, at, data))
        key = entry_key(entry)
        if key in seen:
            problems.append(
                LeaderboardProblem(
                    at,
                    f"duplicate of $.entries[{seen[key]}] (same agent {key[0]!r} version {key[1]!r}, "
                    f"source {key[2]!r}, task {key[3]!r}, budget {key[4]})",
                )
            )
        else:
            seen[key] = i
    return problems


def load_leaderboard(path: str | Path) -> dict[str, Any]:
    """Read, parse and validate a leaderboard file; raises :class:`LeaderboardInvalid`."""
    path = Path(path)
    source = str(path)
    try:
        size = path.stat().st_size
    except OSError as error:
        raise LeaderboardInvalid(
            source, [LeaderboardProblem("$", f"cannot read the file: {error}")]
        ) from None
    if size > MAX_FILE_BYTES:
        raise LeaderboardInvalid(
            source,
            [
                LeaderboardProblem(
                    "$", f"file is {size} bytes; leaderboard files are at most {MAX_FILE_BYTES}"
                )
            ],
        )
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise LeaderboardInvalid(source, [LeaderboardProblem("$", f"not UTF-8 text: {error}")]) from None
    except OSError as error:
        raise LeaderboardInvalid(
            source, [LeaderboardProblem("$", f"cannot read the file: {error}")]
        ) from None
    data = _parse(text, source)
    problems = validate_data(data)
    if problems:
        raise LeaderboardInvalid(source, problems)
    return data
