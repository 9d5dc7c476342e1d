"""``pisac-bench verify RUN_DIR``: re-run a record's configuration from scratch and compare.

The run is repeated to ``env_steps`` (default: the record's checkpoint interval) in a temporary
directory, with the record's seed, options, device and torch threads, and each evaluation it shares
with the record is compared bit for bit (every episode's return). The report also names what differs
between the record and this machine: package versions (a mujoco or dm-control release moves seeded
runs), torch threads, device, CPU and each difference of numerics (CPU flags, kernels, MKL and
oneDNN versions, the settings of :mod:`pisac_bench.numerics`). A record made with
``numerics="portable"`` is rerun in that mode (the command line restarts itself with its settings).
Exit status: 0 identical, 1 different, 2 bad input.
"""

from __future__ import annotations

import dataclasses
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pisac_bench.doctor import cpu_label, package_versions
from pisac_bench.harness.records.run_record import RunRecord, RunRecordError
from pisac_bench.harness.records.types import EvalEntry
from pisac_bench.harness.run.config import RunConfig, check_counts
from pisac_bench.harness.run.interrupt import sigint_stops_at_once
from pisac_bench.harness.run.setup import EnvFactory
from pisac_bench.numerics import numerics_differences
from pisac_bench.validation import positive_int

__all__ = [
    "Verification",
    "evaluation_closeness",
    "format_verification",
    "verification_config",
    "verify_run",
]


@dataclass
class Verification:
    """What :func:`verify_run` found."""

    run_dir: str
    env_steps: int
    compared: int
    """Evaluations compared (those of the record at or before ``env_steps``)."""
    first_difference: dict[str, Any] | None
    """``env_steps``, ``episode``, and the ``recorded`` and ``rerun`` return and mean, or None."""
    versions: dict[str, tuple[str, str]] = field(default_factory=dict)
    """Packages whose version differs: name -> (record's, this machine's)."""
    torch_threads: tuple[Any, Any] = (None, None)
    device: tuple[Any, Any] = (None, None)
    cpu: tuple[Any, Any] = (None, None)
    """The CPU and torch's vector kernels, e.g. ``Intel Xeon (AVX512)``; None where not recorded."""
    numerics_mode: str = "fast"
    """The record's numerics mode (:mod:`pisac_bench.numerics`)."""
    numerics: list[str] = field(default_factory=list)
    """Each way the rerun's numerics (CPU flags, kernels, libraries, settings) differ from the record's."""
    closeness: list[dict[str, Any]] = field(default_factory=list)
    """Per compared evaluation (:func:`evaluation_closeness`): the largest relative difference of
    an episode's return and whether the rerun's returns lie within the record's episode spread."""

    @property
    def numerically_close(self) -> bool:
        """Whether every compared evaluation is close.

        Close: within the record's episode spread, or within :data:`CLOSE_REL_DIFF` of it episode
        by episode.
        """
        return bool(self.closeness) and all(_close(c) for c in self.closeness)

    @property
    def identical(self) -> bool:
        """Whether every compared evaluation is the same, bit for bit."""
        return self.first_difference is None


def verification_config(record: RunRecord, env_steps: int | None) -> RunConfig:
    """The record's config, to ``env_steps``, without its videos, TensorBoard or wall-time limit.

    Raises:
        RunRecordError: no record, a config this version cannot read, or ``env_steps`` beyond what
            the record reached.
    """
    if not record.exists():
        raise RunRecordError(f"{record.dir} holds no run record (no config.json); give a run directory")
    saved = record.config()
    origin = saved.get("origin")
    if origin:
        raise RunRecordError(
            f"{record.dir} was trained outside the harness ({str(origin.get('kind')).replace('_', ' ')}, "
            f"code {origin.get('code')}): verify reruns only what pisac-bench train ran; rerun "
            "that code with the record's seed and compare its evals.json"
        )
    known = {f.name for f in dataclasses.fields(RunConfig)}
    given = dict(saved.get("config", {}))
    unknown = sorted(set(given) - known)
    if unknown:
        raise RunRecordError(
            f"{record.config_path} has config fields {unknown} that this pisac-bench does not know; "
            "verify it with the version that made it"
        )
    try:
        config = RunConfig(**given)
        threads = saved.get("torch_threads", config.torch_threads)
        config = dataclasses.replace(
            config,
            device=saved.get("device", config.device),
            torch_threads=None if threads is None else positive_int(threads, "torch_threads"),
        )
        check_counts(config)
    except (TypeError, ValueError) as error:  # the checks train makes of each count
        raise RunRecordError(
            f"{record.config_path} holds a run config this pisac-bench refuses ({error}): the file "
            "was edited or damaged, or made by another version; restore it from a copy, or verify "
            "it with the version that made it"
        ) from error
    reached = int(record.summary().get("env_steps") or 0)
    if env_steps is None:  # the first checkpoint interval, within the budget
        target = min(config.checkpoint_every_env_steps, config.budget_env_steps)
    else:
        target = int(env_steps)
    if not 1 <= target <= reached:
        raise RunRecordError(
            f"the record in {record.dir} reached {reached} env steps; verify at most that many "
            f"(asked {target})"
        )
    return dataclasses.replace(
        config,
        budget_env_steps=target,
        video_env_steps=(),
        tensorboard=False,
        max_wall_s=None,
    )


def _first_difference(
    recorded: list[EvalEntry], rerun: list[EvalEntry]
) -> tuple[int, dict[str, Any] | None]:
    by_steps = {e["env_steps"]: e for e in rerun}
    compared = 0
    for entry in recorded:
        again = by_steps.get(entry["env_steps"])
        if again is None:
            return compared, {"env_steps": entry["env_steps"], "missing": True}
        compared += 1
        for k, (a, b) in enumerate(zip(entry["returns"], again["returns"], strict=False)):
            if a != b:
                return compared, {
                    "env_steps": entry["env_steps"],
                    "episode": k,
                    "recorded": a,
                    "rerun": b,
                    "recorded_mean": entry["mean_return"],
                    "rerun_mean": again["mean_return"],
                }
    return compared, None


#: An evaluation whose every episode return is within this relative difference of the record's is
#: close even outside the record's episode spread (early evaluations of a near-deterministic policy
#: have almost no spread).
CLOSE_REL_DIFF = 1e-4


def _close(closeness: dict[str, Any]) -> bool:
    return bool(closeness["within_spread"] or closeness["max_rel_diff"] <= CLOSE_REL_DIFF)


def evaluation_closeness(recorded: list[EvalEntry], rerun: list[EvalEntry]) -> list[dict[str, Any]]:
    """How close the rerun's evaluations are to the record's, where they are not bitwise equal.

    Per evaluation both have: ``env_steps``; ``max_rel_diff``, the largest
    ``|rerun - record| / max(|record|, 1)`` over its episodes (the same episode seeds); and
    ``within_spread``, whether every rerun episode's return lies within the record's
    ``[min, max]`` over that evaluation's episodes.

    >>> rec = [{"env_steps": 0, "returns": [10.0, 20.0], "mean_return": 15.0}]
    >>> evaluation_closeness(rec, [{"env_steps": 0, "returns": [10.5, 19.0], "mean_return": 14.75}])
    [{'env_steps': 0, 'max_rel_diff': 0.05, 'within_spread': True}]
    """
    by_steps = {e["env_steps"]: e for e in rerun}
    out = []
    for entry in recorded:
        again = by_steps.get(entry["env_steps"])
        if again is None:
            continue
        pairs = list(zip(entry["returns"], again["returns"], strict=False))
        low, high = min(entry["returns"]), max(entry["returns"])
        out.append(
            {
                "env_steps": entry["env_steps"],
                "max_rel_diff": max(abs(b - a) / max(abs(a), 1.0) for a, b in pairs),
                "within_spread": all(low <= b <= high for _, b in pairs),
            }
        )
    return out


def verify_run(
    run_dir: str | Path,
    env_steps: int | None = None,
    *,
    env_factory: EnvFactory | None = None,
) -> Verification:
    """Re-run the record in ``run_dir`` to ``env_steps`` and compare (see the module docstring)."""
    from pisac_bench.harness.run.train import train

    record = RunRecord(run_dir)
    config = verification_config(record, env_steps)
    saved = record.config()
    # read (and check) the record's evaluations before the rerun, which may take hours
    recorded = [e for e in record.evals() if e["env_steps"] <= config.budget_env_steps]
    with tempfile.TemporaryDirectory(prefix="pisac-bench-verify-") as work, sigint_stops_at_once():
        rerun_dir = Path(work) / "run"
        train(config, rerun_dir, progress=False, env_factory=env_factory, collection_only=True)
        rerun = RunRecord(rerun_dir)
        rerun_config, rerun_evals = rerun.config(), rerun.evals()
    compared, difference = _first_difference(recorded, rerun_evals)
    here, there = package_versions(), saved.get("versions", {})
    versions = {
        name: (str(there.get(name, "unknown")), here[name])
        for name in here
        if name != "pisac-bench" and str(there.get(name, "unknown")) != here[name]
    }
    return Verification(
        run_dir=str(run_dir),
        env_steps=config.budget_env_steps,
        compared=compared,
        first_difference=difference,
        versions=versions,
        torch_threads=(saved.get("torch_threads"), rerun_config.get("torch_threads")),
        device=(saved.get("device"), rerun_config.get("device")),
        cpu=(cpu_label(saved.get("compute", {})), cpu_label(rerun_config.get("compute", {}))),
        numerics_mode=config.numerics,
        closeness=evaluation_closeness(recorded, rerun_evals) if difference else [],
        numerics=numerics_differences(saved.get("numerics", {}), rerun_config.get("numerics", {})),
    )


def _closeness_lines(result: Verification) -> list[str]:
    """The second verdict, for a rerun that is not bitwise identical: how close it is."""
    if not result.closeness:
        return []
    worst = max(result.closeness, key=lambda c: c["max_rel_diff"])
    inside = sum(bool(c["within_spread"]) for c in result.closeness)
    far = [c["env_steps"] for c in result.closeness if not _close(c)]
    verdict = "numerically close" if result.numerically_close else "not numerically close"
    lines = [
        f"{verdict}: the largest relative difference of an episode's return is "
        f"{worst['max_rel_diff']:.3g} (at {worst['env_steps']:,} env steps); the rerun's returns lie "
        f"within the record's episode spread at {inside} of {len(result.closeness)} evaluations, "
        f"within {CLOSE_REL_DIFF:g} of its returns at the others"
        + (f" but {len(far)} (at {', '.join(f'{s:,}' for s in far[:8])} env steps)" if far else "")
    ]
    lines.extend(
        f"  {c['env_steps']:>9,} env steps: largest relative difference {c['max_rel_diff']:.3g}"
        + ("" if c["within_spread"] else ", outside the record's spread")
        for c in result.closeness
    )
    return lines


def format_verification(result: Verification) -> str:
    """The report of a verification, as ``pisac-bench verify`` prints it."""
    lines = [f"verify {result.run_dir} from scratch to {result.env_steps:,} env steps"]
    for what, (recorded, now) in (
        ("torch threads", result.torch_threads),
        ("device", result.device),
        ("cpu", result.cpu),
    ):
        same = "the same" if recorded == now else f"{now} here"
        lines.append(f"  {what}: record {recorded or 'not recorded'}, {same}")
    if result.versions:
        for name, (recorded, now) in sorted(result.versions.items()):
            lines.append(f"  {name}: record {recorded}, {now} here")
    else:
        lines.append("  package versions: the record's")
    lines.append(f"  numerics: {result.numerics_mode}")
    lines.extend(f"    {line}" for line in result.numerics)
    difference = result.first_difference
    if difference is None:
        lines.append(f"identical: all {result.compared} evaluations equal bit for bit")
    elif difference.get("missing"):
        lines.append(f"different: the rerun has no evaluation at {difference['env_steps']:,} env steps")
    else:
        lines.append(
            f"different: first at {difference['env_steps']:,} env steps, episode {difference['episode']}: "
            f"record {difference['recorded']!r}, rerun {difference['rerun']!r} (means "
            f"{difference['recorded_mean']!r} and {difference['rerun_mean']!r}); "
            f"{result.compared - 1} evaluations before it are identical"
        )
        lines.extend(_closeness_lines(result))
        moved = [n for n in ("mujoco", "dm-control") if n in result.versions]
        if moved:
            lines.append(
                f"  {' and '.join(moved)} differ from the record's: a simulator release moves seeded "
                "runs (docs/reproducing.md); install requirements/cpu-lock.txt to repeat the record"
            )
        recorded_cpu, this_cpu = result.cpu
        if result.numerics_mode == "portable" and not moved:
            lines.append(
                "  the record is in portable numerics, which should repeat on any x86-64 CPU with "
                "AVX2: a difference with the record's versions is a finding (docs/reproducing.md, "
                "'Bit for bit on any x86-64 CPU'): please report it with this output"
            )
        elif recorded_cpu != this_cpu:
            lines.append(
                (
                    "  the record names no CPU"
                    if recorded_cpu is None
                    else "  the CPU differs from the record's"
                )
                + ": in fast numerics the libraries' kernels for "
                "other vector units round differently, so the record repeats bit for bit only on its "
                "kind of CPU; records made with --numerics portable repeat on any x86-64 CPU with AVX2"
            )
    return "\n".join(lines)
