"""Per-seed evaluation curves in one long CSV format: export from any records, import from elsewhere.

The format (one row per evaluation episode, or per evaluation where only its mean is known)::

    agent,task,seed,env_steps,episode,return
    pisac,cartpole-swingup,0,100000,0,801.2
    DrQ-v2,cheetah-run,1,100000,mean,512.3

- ``task``: a benchmark task (``cheetah-run``); ``seed``: an int >= 0; ``env_steps``: the env
  steps of training at the evaluation (agent steps x action repeat), an int >= 0;
- ``episode``: the episode's index in its evaluation (0, 1, ...), or ``mean`` for a row that is the
  evaluation's mean return (a file of published curves often has only that);
- ``return``: the episode's return (or the mean), in [0, 1000].

``pisac-bench leaderboard export --curves`` writes it from run records (every episode of
``evals.json``) and from the DrQ/DrQ-v2 per-seed files; ``pisac-bench import`` turns it into run
records marked ``imported`` (:func:`import_curves`), which reports and leaderboards show as such.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
from collections import defaultdict
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np

from pisac_bench.doctor import package_versions
from pisac_bench.harness.records.run_lock import own_run_dir
from pisac_bench.harness.records.run_record import RunRecord, RunRecordError, find_runs
from pisac_bench.harness.records.storage import atomic_write_text, writing
from pisac_bench.harness.records.types import ConfigRecord, EvalEntry, RunSummary
from pisac_bench.tasks import (
    DEFAULT_PROTOCOL,
    MILESTONES_ENV_STEPS,
    TASKS,
    max_episode_return,
    protocol_record,
)

__all__ = [
    "CURVE_COLUMNS",
    "IMPORT_FIELDS",
    "ORIGIN_IMPORTED",
    "CurvesError",
    "curves_from_records",
    "curves_from_reference",
    "format_imported",
    "import_curves",
    "read_curves",
    "select_curves",
    "write_curves",
]

#: The columns of the long format, in order.
CURVE_COLUMNS = ("agent", "task", "seed", "env_steps", "episode", "return")
#: ``config.json`` ``origin.kind`` of an imported run.
ORIGIN_IMPORTED = "imported"
#: What an import must say of where its numbers come from (all required, non-empty).
IMPORT_FIELDS = ("source", "code", "hardware", "protocol_statement")
#: The ``episode`` of a row that holds an evaluation's mean return.
MEAN = "mean"

#: ``(agent, task, seed)`` -> ``{env_steps: [episode returns] or the mean}``.
Curves = dict[tuple[str, str, int], dict[int, list[float] | float]]


class CurvesError(ValueError):
    """A curves file (or an import's provenance) is unusable; the message names file and line."""


def _int(text: str, what: str, where: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise CurvesError(f"{where}: {what} {text!r} is not a number") from None
    if not value.is_integer() or value < 0:
        raise CurvesError(f"{where}: {what} {text!r} is not a whole number >= 0")
    return int(value)


def _return(text: str, task: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise CurvesError(f"{where}: return {text!r} is not a number") from None
    bound = max_episode_return(task)
    if not math.isfinite(value) or not 0 <= value <= bound:
        raise CurvesError(
            f"{where}: return {text!r} is outside [0, {bound:g}] (a suite episode's range)"
        )
    return value


def read_curves(path: str | Path) -> Curves:
    """The curves of a long CSV file (see the module docstring).

    Raises:
        CurvesError: a missing column, an unknown task, a bad number, an episode given twice, a
            point with both episodes and a mean, or a point whose episode indices are not 0..n-1;
            each names the file and line.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise CurvesError(f"cannot read {path}: {error.strerror or error}") from None
    except UnicodeDecodeError as error:
        raise CurvesError(
            f"{path} is not UTF-8 text ({error}); save it as a UTF-8 CSV file with the header "
            f"{','.join(CURVE_COLUMNS)}"
        ) from None
    reader = csv.DictReader(io.StringIO(text))
    missing = [c for c in CURVE_COLUMNS if c not in (reader.fieldnames or ())]
    if missing:
        raise CurvesError(
            f"{path}: no column {', '.join(missing)}; the header must be {','.join(CURVE_COLUMNS)}"
        )
    episodes: dict[tuple[str, str, int], dict[int, dict[str, float]]] = defaultdict(
        lambda: defaultdict(dict)
    )
    for line, row in enumerate(reader, start=2):
        where = f"{path}:{line}"
        agent, task = (row["agent"] or "").strip(), (row["task"] or "").strip()
        if not agent:
            raise CurvesError(f"{where}: no agent")
        if task not in TASKS:
            raise CurvesError(f"{where}: task {task!r} is not a benchmark task ({', '.join(TASKS)})")
        seed = _int(row["seed"] or "", "seed", where)
        env_steps = _int(row["env_steps"] or "", "env_steps", where)
        episode = (row["episode"] or "").strip()
        if episode != MEAN:
            episode = str(_int(episode, "episode", where))
        point = episodes[(agent, task, seed)][env_steps]
        if episode in point:
            raise CurvesError(
                f"{where}: episode {episode} of {agent} {task} seed {seed} at {env_steps} env steps is given twice"
            )
        point[episode] = _return(row["return"] or "", task, where)
    curves: Curves = {}
    for key, points in episodes.items():
        curve: dict[int, list[float] | float] = {}
        for env_steps, point in sorted(points.items()):
            name = f"{path}: {key[0]} {key[1]} seed {key[2]} at {env_steps} env steps"
            if MEAN in point:
                if len(point) > 1:
                    raise CurvesError(
                        f"{name} has both episode rows and a mean row: give one or the other"
                    )
                curve[env_steps] = point[MEAN]
                continue
            indices = sorted(int(k) for k in point)
            if indices != list(range(len(indices))):
                raise CurvesError(f"{name}: episodes {indices}; number them 0 to {len(indices) - 1}")
            curve[env_steps] = [point[str(k)] for k in indices]
        curves[key] = curve
    if not curves:
        raise CurvesError(f"{path} has a header and no rows")
    return curves


def _rows(
    curves: Mapping[tuple[str, str, Any], Mapping[int, list[float] | float]],
) -> Iterable[list[Any]]:
    for (agent, task, seed), curve in curves.items():
        for env_steps, value in sorted(curve.items()):
            if isinstance(value, list):
                for episode, episode_return in enumerate(value):
                    yield [agent, task, seed, env_steps, episode, repr(float(episode_return))]
            else:
                yield [agent, task, seed, env_steps, MEAN, repr(float(value))]


def write_curves(
    curves: Mapping[tuple[str, str, Any], Mapping[int, list[float] | float]], path: str | Path | None
) -> str:
    """The long CSV of ``curves`` (floats written exactly, ``repr``); to ``path`` when given."""
    handle = io.StringIO()
    writer = csv.writer(handle, lineterminator="\n")
    writer.writerow(CURVE_COLUMNS)
    writer.writerows(_rows(curves))
    text = handle.getvalue()
    if path is not None:
        with writing(Path(path), "writing the curves"):
            atomic_write_text(Path(path), text)
    return text


def select_curves(
    curves: Curves,
    agents: Iterable[str] | None = None,
    tasks: Iterable[str] | None = None,
    max_env_steps: int | None = None,
) -> Curves:
    """The curves of ``agents`` on ``tasks`` (None: all), with their points up to ``max_env_steps``.

    A curve left with no point is dropped.

    Raises:
        ValueError: an agent or task named that no curve has (the ones there are listed).

    Example:
        >>> c = {("DrQ", "cheetah-run", 0): {0: 1.0, 4000: 2.0}, ("x", "cheetah-run", 0): {0: 3.0}}
        >>> select_curves(c, agents=["DrQ"], max_env_steps=1000)
        {('DrQ', 'cheetah-run', 0): {0: 1.0}}
    """
    for what, wanted, present in (
        ("agent", agents, {key[0] for key in curves}),
        ("task", tasks, {key[1] for key in curves}),
    ):
        unknown = sorted(set(wanted or ()) - present)
        if unknown:
            raise ValueError(
                f"no curve of {what} {', '.join(map(repr, unknown))}; the curves have: "
                f"{', '.join(sorted(present))}"
            )
    kept: Curves = {}
    for key, curve in curves.items():
        if (agents is not None and key[0] not in agents) or (tasks is not None and key[1] not in tasks):
            continue
        points = {s: v for s, v in curve.items() if max_env_steps is None or s <= max_env_steps}
        if points:
            kept[key] = points
    return kept


def curves_from_records(paths: Iterable[str | Path]) -> Curves:
    """Every evaluation episode of the run records under ``paths`` (agent as its record names it).

    Raises:
        ValueError: no run record there, or two records of one agent, task and seed.
    """
    curves: Curves = {}
    for run_dir in find_runs(paths):
        record = RunRecord(run_dir)
        config = record.config()["config"]
        key = (str(config["agent"]), str(config["task"]), int(config["seed"]))
        if key in curves:
            raise ValueError(
                f"two run records of {key[0]} {key[1]} seed {key[2]} under the paths given ({run_dir})"
            )
        curves[key] = {int(e["env_steps"]): [float(r) for r in e["returns"]] for e in record.evals()}
    return curves


def curves_from_reference(reference_dir: str | Path) -> Curves:
    """The DrQ and DrQ-v2 per-seed curves of a reference directory (each point a mean of 10 episodes).

    ``reference_dir`` holds ``drq_dmc_planet_bench.csv``, ``drq_dmc_dreamer_bench.csv`` and
    ``drqv2_curves/`` (:mod:`pisac_bench.leaderboards.reference`). The two DrQ files name the
    agent ``DrQ (PlaNet action repeats)`` and ``DrQ (action repeat 2)``; seeds that are not
    whole numbers, and tasks outside the benchmark, are left out.
    """
    from pisac_bench.leaderboards.reference import drq_rows, drqv2_rows, task_name

    root = Path(reference_dir)
    sources = (
        ("DrQ (PlaNet action repeats)", root / "drq_dmc_planet_bench.csv", drq_rows),
        ("DrQ (action repeat 2)", root / "drq_dmc_dreamer_bench.csv", drq_rows),
        ("DrQ-v2", root / "drqv2_curves", drqv2_rows),
    )
    missing = [str(path) for _, path, _ in sources if not path.exists()]
    if missing:
        raise ValueError(f"{root} lacks {', '.join(missing)}: give the directory of the reference files")
    curves: Curves = defaultdict(dict)
    for agent, path, read in sources:
        for raw_task, seed, env_steps, value in read(path):
            task = task_name(raw_task)
            if task is not None and seed.isdigit():
                curves[(agent, task, int(seed))][env_steps] = value
    return dict(curves)


def _checked_provenance(provenance: Mapping[str, Any]) -> dict[str, str]:
    missing = [f for f in IMPORT_FIELDS if not str(provenance.get(f) or "").strip()]
    if missing:
        options = ", ".join("--" + f.replace("_", "-") for f in missing)
        raise CurvesError(
            f"an import must say where its numbers come from: give {options} (the protocol "
            "statement says how the runs followed the protocol: action repeat, evaluation "
            "episodes, deterministic policy, what differs)"
        )
    return {f: str(provenance[f]).strip() for f in IMPORT_FIELDS}


def import_curves(csv_path: str | Path, root: str | Path, provenance: Mapping[str, Any]) -> list[Path]:
    """Run records ``root/AGENT/TASK/seed_N`` marked ``imported``, one per curve of ``csv_path``.

    ``provenance`` gives :data:`IMPORT_FIELDS`. Each record's ``evals.json`` holds the curve's
    points (a mean-only point as one return, with ``mean_only``); a point at 100k or 500k env
    steps is a milestone. Everything is checked before the first file is written.

    Raises:
        CurvesError: a bad file or missing provenance (nothing written).
        RunRecordError: a target directory already holds a record (nothing written).
    """
    origin = {"kind": ORIGIN_IMPORTED, **_checked_provenance(provenance)}
    csv_path = Path(csv_path)
    curves = read_curves(csv_path)
    origin["csv"] = csv_path.name
    origin["csv_sha256"] = hashlib.sha256(csv_path.read_bytes()).hexdigest()
    targets = {key: Path(root) / key[0] / key[1] / f"seed_{key[2]}" for key in curves}
    taken = [str(path) for path in targets.values() if RunRecord(path).exists()]
    if taken:
        raise RunRecordError(
            f"{len(taken)} target directories already hold run records ({', '.join(taken[:3])}"
            f"{', ...' if len(taken) > 3 else ''}): import into another --root (nothing written)"
        )
    written = []
    for key, path in targets.items():
        with own_run_dir(path):
            _write_imported(RunRecord(path), key, curves[key], origin)
        written.append(path)
    return written


def format_imported(run_dirs: Iterable[str | Path]) -> str:
    """What an import wrote, a line per agent and task: the seeds of ``ROOT/AGENT/TASK/seed_N``.

    >>> print(format_imported(["r/DrQ-v2/cheetah-run/seed_2", "r/DrQ-v2/cheetah-run/seed_1",
    ...                        "r/DrQ-v2/walker-walk/seed_1"]))
    DrQ-v2 (2 tasks, 3 runs):
      cheetah-run: seeds 1 2
      walker-walk: seeds 1
    """
    seeds: dict[str, dict[str, list[int]]] = defaultdict(lambda: defaultdict(list))
    for run_dir in run_dirs:
        path = Path(run_dir)
        seeds[path.parent.parent.name][path.parent.name].append(int(path.name.removeprefix("seed_")))
    lines = []
    for agent in sorted(seeds):
        tasks = seeds[agent]
        runs = sum(len(v) for v in tasks.values())
        lines.append(
            f"{agent} ({len(tasks)} task{'s' * (len(tasks) != 1)}, {runs} run{'s' * (runs != 1)}):"
        )
        for task in sorted(tasks):
            lines.append(f"  {task}: seeds {' '.join(str(n) for n in sorted(tasks[task]))}")
    return "\n".join(lines)


def _write_imported(
    record: RunRecord,
    key: tuple[str, str, int],
    curve: Mapping[int, list[float] | float],
    origin: dict[str, Any],
) -> None:
    agent, task, seed = key
    evals: list[dict[str, Any]] = []
    for env_steps, value in sorted(curve.items()):
        returns = value if isinstance(value, list) else [value]
        entry: dict[str, Any] = {
            "env_steps": env_steps,
            "agent_steps": None,  # not known of a run made elsewhere
            "updates": None,
            "returns": returns,
            "mean_return": float(np.mean(returns)),
            "milestone": env_steps in MILESTONES_ENV_STEPS,
        }
        if not isinstance(value, list):
            entry["mean_only"] = True  # one return: the evaluation's mean, as the source gave it
        evals.append(entry)
    counts = {len(v) for v in curve.values() if isinstance(v, list)}
    episodes = (
        counts.pop() if len(counts) == 1 and all(isinstance(v, list) for v in curve.values()) else None
    )
    budget = max(curve)
    config: ConfigRecord = {
        "identity": {
            "agent": agent,
            "task": task,
            "seed": seed,
            "origin": {"kind": ORIGIN_IMPORTED, "code": origin["code"]},
        },
        "config": {
            "agent": agent,
            "task": task,
            "seed": seed,
            "budget_env_steps": budget,
            "agent_config": {},
            "eval_episodes": episodes,
        },
        "resolved": {
            "eval_episodes": episodes,
            "milestones_env_steps": [m for m in MILESTONES_ENV_STEPS if m in curve],
        },
        "origin": origin,
        "agent_class": origin["code"],
        "protocol": protocol_record(DEFAULT_PROTOCOL),
        "off_protocol_reasons": [],
        "versions": {"pisac-bench": package_versions()["pisac-bench"]},
        "device": origin["hardware"],
    }
    summary: RunSummary = {
        "status": "finished",
        "reason": None,
        "agent": agent,
        "task": task,
        "seed": seed,
        "budget_env_steps": budget,
        "env_steps": budget,
        "evals": len(evals),
        "last_eval_mean_return": evals[-1]["mean_return"],
        "milestones": {str(e["env_steps"]): e["mean_return"] for e in evals if e["milestone"]},
        "off_protocol": False,
    }
    record.write_config(config)
    record.write_evals(cast(list[EvalEntry], evals))
    record.write_summary(summary)
