"""Measured leaderboard entries from run records, merging, and atomic writes.

Only finished, on-protocol runs of this protocol that reached the milestone become entries; every
other run is refused with its reason (:class:`BuildRefused`), and nothing is written. Runs are
grouped by agent, agent options and task; each group gives one entry per milestone it reached.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from pisac_bench.harness.records.run_record import RunRecord, atomic_write_text, find_runs
from pisac_bench.harness.records.storage import file_sha256
from pisac_bench.harness.records.types import ConfigRecord, RunSummary
from pisac_bench.leaderboards.validate import (
    SCHEMA_VERSION,
    LeaderboardInvalid,
    LeaderboardProblem,
    entry_key,
    validate_data,
)
from pisac_bench.leaderboards.versions import run_versions
from pisac_bench.stats import mean_std
from pisac_bench.tasks import DEFAULT_PROTOCOL, MILESTONES_ENV_STEPS, protocol_hash, protocol_record

__all__ = [
    "HASHED_RECORD_FILES",
    "BuildRefused",
    "empty_leaderboard",
    "file_protocol",
    "measured_entries",
    "merge_entries",
    "record_hashes",
    "record_problems",
    "scored_entry",
    "write_leaderboard",
]


class BuildRefused(ValueError):
    """Some run records cannot become leaderboard entries; ``refused`` maps run dir -> reason."""

    def __init__(self, refused: dict[str, str]) -> None:
        self.refused = refused
        lines = "\n".join(f"  {path}: {reason}" for path, reason in refused.items())
        super().__init__(
            f"{len(refused)} run records refused (nothing written):\n{lines}\n"
            "Finish or re-run them, or pass --skip-refused to build from the others."
        )


def file_protocol(data: dict[str, Any]) -> str:
    """The protocol a leaderboard's entries follow: its ``protocol.name``, by default ``pisac``."""
    return str(data["protocol"].get("name", DEFAULT_PROTOCOL))


def empty_leaderboard(description: str = "", protocol: str = DEFAULT_PROTOCOL) -> dict[str, Any]:
    """A leaderboard with no entries, of this package's ``protocol`` (a variant is named in it)."""
    return {
        "schema_version": SCHEMA_VERSION,
        "benchmark": "pisac-bench",
        "protocol": protocol_record(protocol),
        "description": description,
        "sources": {},
        "entries": [],
    }


def scored_entry(
    agent: dict[str, Any],
    task: str,
    budget_env_steps: int,
    scores: list[dict[str, Any]],
    provenance: dict[str, Any],
    evaluation: dict[str, Any],
) -> dict[str, Any]:
    """A leaderboard entry with per-seed ``scores``; mean, std and count computed from them."""
    mean, std = mean_std([s["score"] for s in scores])
    return {
        "agent": agent,
        "task": task,
        "budget_env_steps": budget_env_steps,
        "scores": scores,
        "mean": mean,
        "std": std,
        "n_seeds": len(scores),
        "provenance": provenance,
        "evaluation": evaluation,
    }


def _refusal(config: ConfigRecord, summary: RunSummary, protocol: str) -> str | None:
    if summary.get("status") != "finished":
        reason = summary.get("reason")
        return f"status {summary.get('status')!r}" + (f" ({reason})" if reason else "")
    if config.get("off_protocol_reasons"):
        return "off-protocol: " + "; ".join(config["off_protocol_reasons"])
    ran = config.get("protocol", {})
    wanted = protocol_record(protocol)
    if ran.get("hash") != wanted["hash"]:
        name = ran.get("name", DEFAULT_PROTOCOL)
        hint = f"; build its own leaderboard with --protocol {name}" if name != protocol else ""
        return (
            f"protocol {name} {ran.get('version')} (hash {ran.get('hash')}) is not this "
            f"leaderboard's {protocol} {wanted['version']} (hash {wanted['hash']}){hint}"
        )
    if not summary.get("milestones"):
        return f"reached no milestone ({summary.get('env_steps')} env steps; milestones {list(MILESTONES_ENV_STEPS)})"
    return None


def _row_key(config: ConfigRecord) -> tuple[str, str, str]:
    """A run's leaderboard row: its agent, its options (JSON) and its task.

    A transfer run's options include what its row depends on of its source: the source's agent,
    task, options and the frozen parts (not its seed or run directory, which are per run); a run
    trained outside the harness, its origin's kind and code.
    """
    cfg = config["config"]
    options = dict(cfg.get("agent_config", {}))
    source = config.get("init_representation")
    if source is not None:
        keys = ("agent", "task", "agent_config", "frozen")
        options["init_representation"] = {key: source[key] for key in keys}
    origin = config.get("origin")
    if origin:  # a loop of one's own: one row per code reference, never beside train's runs
        options["origin"] = {"kind": origin["kind"], "code": origin["code"]}
    return cfg["agent"], json.dumps(options, sort_keys=True), cfg["task"]


def measured_entries(
    run_paths: list[str | Path],
    *,
    skip_refused: bool = False,
    agent_name: str | None = None,
    protocol: str = DEFAULT_PROTOCOL,
) -> tuple[list[dict[str, Any]], dict[str, str]]:
    """Entries from the run records under ``run_paths``, and the refused runs with their reasons.

    Raises :class:`BuildRefused` if a run is refused and ``skip_refused`` is false, and
    ``ValueError`` if no run record is found. ``agent_name`` renames the agent in the entries;
    runs of another ``protocol`` than the one given are refused.
    """
    groups: dict[tuple[str, str, str], list[tuple[Path, ConfigRecord, RunSummary]]] = defaultdict(list)
    refused: dict[str, str] = {}
    for path in find_runs(run_paths):
        record = RunRecord(path)
        try:
            config, summary = record.config(), record.summary()
            # Scores come from evals.json's episode returns; a summary that disagrees is refused.
            summary = {**summary, "milestones": record.checked_milestones()}
        except Exception as error:  # an unreadable or inconsistent record is refused, never half-read
            refused[str(path)] = f"unusable run record: {error}"
            continue
        reason = _refusal(config, summary, protocol)
        if reason:
            refused[str(path)] = reason
            continue
        groups[_row_key(config)].append((path, config, summary))
    if refused and not skip_refused:
        raise BuildRefused(refused)
    options: dict[tuple[str, str], list[str]] = defaultdict(list)
    for agent, agent_config, task in groups:
        options[(agent, task)].append(agent_config)
    for (agent, task), configs in options.items():
        if len(configs) > 1:
            raise ValueError(
                f"runs of {agent} on {task} with different agent options ({' and '.join(configs)}) "
                "would be one leaderboard row: build each set separately, naming it with --agent-name"
            )
    entries = []
    for (agent, agent_config, task), runs in sorted(groups.items()):
        seeds = [int(c["config"]["seed"]) for _, c, _ in runs]
        if len(set(seeds)) != len(seeds):
            dirs = ", ".join(str(p) for p, _, _ in runs)
            raise ValueError(f"two run records of {agent} on {task} have the same seed: {dirs}")
        for budget in MILESTONES_ENV_STEPS:
            reached = [(p, c, s) for p, c, s in runs if str(budget) in s["milestones"]]
            if not reached:
                continue
            reached.sort(key=lambda r: int(r[1]["config"]["seed"]))
            entries.append(_entry(agent, agent_config, task, budget, reached, agent_name, protocol))
    return entries, refused


def _entry(
    agent: str,
    agent_config: str,
    task: str,
    budget: int,
    reached: list[tuple[Path, ConfigRecord, RunSummary]],
    agent_name: str | None,
    protocol: str,
) -> dict[str, Any]:
    """The measured entry of the runs in ``reached`` (sorted by seed) at ``budget``."""
    scores = [
        {"seed": int(c["config"]["seed"]), "score": float(s["milestones"][str(budget)])}
        for _, c, s in reached
    ]
    first = reached[0][1]
    version = first["versions"].get("pisac-bench", "")
    options = json.loads(agent_config)
    source = options.pop("init_representation", None)
    options.pop("origin", None)  # in each run's origin, and the code in the agent's source
    agent_entry = {
        "name": agent_name or agent,
        "version": version,
        "source": first.get("agent_class", agent),
        "config": options,
        **({"init_representation": source} if source is not None else {}),
    }
    origin = first.get("origin") or {}
    if origin.get("kind") == "imported":
        return scored_entry(
            agent_entry,
            task,
            budget,
            scores,
            imported_provenance(origin, reached),
            {"episodes": first["resolved"].get("eval_episodes"), "deterministic": None},
        )
    runs = [
        {
            **_run_identity(Path(p), c),
            "device": str(c.get("device", "")),
            "dtype": str(c.get("dtype", "")),
            "versions": run_versions(c.get("versions", {})),
            "numerics": run_numerics(c),
            **_source_run(c),
            **({"origin": run_origin(c["origin"])} if c.get("origin") else {}),
        }
        for p, c, _ in reached
    ]
    return scored_entry(
        agent_entry,
        task,
        budget,
        scores,
        {
            "kind": "measured",
            "protocol_hash": protocol_hash(protocol),
            "package_version": version,
            "runs": runs,
        },
        {
            "episodes": int(first["resolved"]["eval_episodes"]),
            "deterministic": True,
            "action_repeat": int(first["resolved"]["action_repeat"]),
        },
    )


def imported_provenance(
    origin: dict[str, Any], reached: list[tuple[Path, ConfigRecord, RunSummary]]
) -> dict[str, Any]:
    """The provenance of an entry of imported runs.

    Where the numbers come from, as the import stated it (source, code, hardware, protocol
    statement), and each run's record digests.
    """
    from pisac_bench.leaderboards.curves import IMPORT_FIELDS

    return {
        "kind": "imported",
        **{key: str(origin[key]) for key in IMPORT_FIELDS},
        "runs": [_run_identity(Path(p), c) for p, c, _ in reached],
    }


def _run_identity(run_dir: Path, config: ConfigRecord) -> dict[str, Any]:
    """A run in its entry: its id (``AGENT/TASK/seed_N``), seed and the digests of its record."""
    cfg = config["config"]
    return {
        "run_id": f"{cfg['agent']}/{cfg['task']}/seed_{cfg['seed']}",
        "seed": int(cfg["seed"]),
        "config_sha256": file_sha256(run_dir / "config.json"),
        "records_sha256": record_hashes(run_dir),
    }


#: The files of a run record that a measured entry is built from, hashed into its entry.
HASHED_RECORD_FILES = ("config.json", "evals.json", "summary.json")


def record_hashes(run_dir: Path) -> dict[str, str]:
    """The sha256 of each of :data:`HASHED_RECORD_FILES` in ``run_dir``."""
    return {name: file_sha256(run_dir / name) for name in HASHED_RECORD_FILES}


def record_problems(data: dict[str, Any], records_dir: str | Path) -> list[str]:
    """What differs between ``data``'s measured entries and the run records under ``records_dir``.

    Each measured run is looked up as ``records_dir/<run_id>`` (``AGENT/TASK/seed_N``, the layout
    ``train`` and ``sweep`` write); its files' sha256 must be the entry's ``records_sha256`` (and
    ``config_sha256``), and its score the mean of evals.json's episode returns at the budget.
    Returns one line per problem (empty: everything matches).
    """
    problems = []
    for i, entry in enumerate(data["entries"]):
        provenance = entry["provenance"]
        if provenance.get("kind") not in ("measured", "imported"):
            continue
        scores = {s["seed"]: s["score"] for s in entry["scores"]}
        for run in provenance["runs"]:
            where = f"$.entries[{i}] ({run['run_id']})"
            run_dir = Path(records_dir) / run["run_id"]
            if not (run_dir / "config.json").is_file():
                problems.append(f"{where}: no run record at {run_dir}")
                continue
            expected = {"config.json": run["config_sha256"], **run.get("records_sha256", {})}
            if "records_sha256" not in run:
                problems.append(
                    f"{where}: carries no records_sha256 (built before they were); rebuild it"
                )
            for name, digest in sorted(expected.items()):
                path = run_dir / name
                actual = file_sha256(path) if path.is_file() else "missing"
                if actual != digest:
                    problems.append(f"{where}: {path} has sha256 {actual}, the entry says {digest}")
            try:
                score = RunRecord(run_dir).checked_milestones().get(str(entry["budget_env_steps"]))
            except (OSError, ValueError) as error:
                problems.append(f"{where}: {error}")
                continue
            if score != scores.get(run["seed"]):
                problems.append(
                    f"{where}: the entry gives seed {run['seed']} {scores.get(run['seed'])}, its "
                    f"evals.json {score}"
                )
    return problems


def run_numerics(config: ConfigRecord) -> dict[str, Any]:
    """A run's numerics in its entry: mode, CPU, torch's kernels and the CPU's relevant flags.

    Records made before numerics were recorded give what their ``compute`` names (the CPU and
    kernels, or None) and mode ``fast``, the only mode there was.

    >>> run_numerics({"compute": {"cpu": "AMD EPYC", "cpu_capability": "AVX2"}})
    {'mode': 'fast', 'cpu': 'AMD EPYC', 'cpu_capability': 'AVX2', 'cpu_flags': None}
    """
    numerics, compute = config.get("numerics") or {}, config.get("compute") or {}
    return {
        "mode": str(numerics.get("mode", "fast")),
        "cpu": numerics.get("cpu", compute.get("cpu")),
        "cpu_capability": numerics.get("torch_cpu_capability", compute.get("cpu_capability")),
        "cpu_flags": numerics.get("cpu_flags"),
    }


def run_origin(origin: dict[str, Any]) -> dict[str, Any]:
    """A run's ``origin`` in its entry, for a run trained outside ``train``.

    Its kind, its code reference and what the user stated of its loop (:mod:`pisac_bench.own_loop`).
    """
    return {
        "kind": str(origin["kind"]),
        "code": str(origin["code"]),
        "settings": dict(origin.get("settings", {})),
    }


def _source_run(config: ConfigRecord) -> dict[str, Any]:
    """A transfer run's ``init_representation`` in its entry: which source run, and its state."""
    source = config.get("init_representation")
    if source is None:
        return {}
    keys = ("run_dir", "seed", "env_steps", "agent_state_sha256")
    return {"init_representation": {key: source[key] for key in keys}}


def merge_entries(
    data: dict[str, Any], entries: list[dict[str, Any]], *, replace: bool = False
) -> dict[str, Any]:
    """``data`` with ``entries`` added; refuses another protocol and duplicate entries.

    With ``replace``, a new entry takes the place of the old one with the same key instead.
    """
    problems = []
    wanted = protocol_record(file_protocol(data))
    if data["protocol"]["hash"] != wanted["hash"]:
        problems.append(
            LeaderboardProblem(
                "$.protocol.hash",
                f"the file's protocol {file_protocol(data)} {data['protocol']['version']} "
                f"({data['protocol']['hash']}) is not this package's {wanted['version']} "
                f"({wanted['hash']}): protocols cannot be mixed",
            )
        )
    merged_entries = list(data["entries"])
    existing = {entry_key(e): i for i, e in enumerate(merged_entries)}
    for entry in entries:
        key = entry_key(entry)
        if key not in existing:
            merged_entries.append(entry)
        elif replace:
            merged_entries[existing[key]] = entry
        else:
            problems.append(
                LeaderboardProblem(
                    f"$.entries[{existing[key]}]",
                    f"already holds {key[0]} {key[1]} on {key[3]} at {key[4]} env steps; "
                    "pass --replace to replace it",
                )
            )
    if problems:
        raise LeaderboardInvalid("the merge", problems)
    return {**data, "entries": merged_entries}


def write_leaderboard(data: dict[str, Any], path: str | Path) -> None:
    """Validate ``data``, then write it atomically (temp file + rename); nothing on error."""
    problems = validate_data(data)
    if problems:
        raise LeaderboardInvalid(str(path), problems)
    atomic_write_text(Path(path), json.dumps(data, indent=1, allow_nan=False) + "\n")
