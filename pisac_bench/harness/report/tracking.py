"""How closely two runs' training metrics track each other (bf16 against fp32 of the same seed, say).

The windows of both runs' ``metrics.jsonl`` (means over ``metrics_every_updates`` updates or
pre-training steps) are matched by their counters (``pretrain_updates``, ``updates``), up to an env
step. Per metric both runs have, over the matched windows, with run A the reference:

- ``windows``: how many windows matched;
- ``mean_a``, ``mean_b``: the metric's mean over them in each run;
- ``max_abs_diff``: the largest ``|a - b|`` of a window;
- ``relative_diff``: ``mean |a - b| / mean |a|``;
- ``correlation``: Pearson's r of the two series (None with fewer than 3 windows or a constant one).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pisac_bench.harness.records.types import MetricLine
from pisac_bench.harness.run.checkpoint import METRIC_COUNTERS

__all__ = ["MetricTracking", "format_eval_pairs", "format_tracking", "metric_tracking"]


@dataclass(frozen=True)
class MetricTracking:
    """One metric of two runs over their matched windows (see the module docstring)."""

    metric: str
    windows: int
    mean_a: float
    mean_b: float
    max_abs_diff: float
    relative_diff: float
    correlation: float | None


def _pearson(a: Sequence[float], b: Sequence[float]) -> float | None:
    if len(a) < 3:
        return None
    mean_a, mean_b = sum(a) / len(a), sum(b) / len(b)
    cov = sum((x - mean_a) * (y - mean_b) for x, y in zip(a, b, strict=True))
    var_a = sum((x - mean_a) ** 2 for x in a)
    var_b = sum((y - mean_b) ** 2 for y in b)
    if var_a == 0 or var_b == 0:
        return None
    return cov / math.sqrt(var_a * var_b)


def _windows(
    lines: Sequence[MetricLine], up_to_env_steps: int | None
) -> dict[tuple[int, int], MetricLine]:
    return {
        (int(line.get("pretrain_updates", 0)), int(line["updates"])): line
        for line in lines
        if up_to_env_steps is None or line["env_steps"] <= up_to_env_steps
    }


def metric_tracking(
    lines_a: Sequence[MetricLine], lines_b: Sequence[MetricLine], up_to_env_steps: int | None = None
) -> list[MetricTracking]:
    """Per metric (sorted by name), how closely run B's windows track run A's.

    Raises:
        ValueError: the runs have no window in common (other schedules or metric intervals).

    Example:
        >>> a = [{"updates": u, "env_steps": 10 * u, "loss": float(u)} for u in (1, 2, 3)]
        >>> b = [{"updates": u, "env_steps": 10 * u, "loss": u + 0.5} for u in (1, 2, 3, 4)]
        >>> (row,) = metric_tracking(a, b)
        >>> row.windows, row.max_abs_diff, row.relative_diff, row.correlation
        (3, 0.5, 0.25, 1.0)
    """
    windows_a, windows_b = _windows(lines_a, up_to_env_steps), _windows(lines_b, up_to_env_steps)
    common = sorted(set(windows_a) & set(windows_b))
    if not common:
        raise ValueError(
            "the two runs have no metrics window in common (their counters differ: other schedules "
            "or --metrics-every-updates?)"
        )
    names = sorted(
        {k for key in common for k in windows_a[key] if k not in METRIC_COUNTERS}
        & {k for key in common for k in windows_b[key] if k not in METRIC_COUNTERS}
    )
    rows = []
    for name in names:
        keys = [k for k in common if name in windows_a[k] and name in windows_b[k]]
        a = [float(windows_a[k][name]) for k in keys]
        b = [float(windows_b[k][name]) for k in keys]
        diffs = [abs(x - y) for x, y in zip(a, b, strict=True)]
        scale = sum(abs(x) for x in a) / len(a)
        rows.append(
            MetricTracking(
                metric=name,
                windows=len(keys),
                mean_a=sum(a) / len(a),
                mean_b=sum(b) / len(b),
                max_abs_diff=max(diffs),
                relative_diff=(sum(diffs) / len(diffs)) / scale if scale > 0 else math.inf,
                correlation=_pearson(a, b),
            )
        )
    return rows


def format_tracking(rows: Sequence[MetricTracking], name_a: str, name_b: str) -> str:
    """A Markdown table of :func:`metric_tracking`'s rows."""
    out = [
        f"| metric | windows | mean {name_a} | mean {name_b} | max abs diff | relative diff | r |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        r = "n/a" if row.correlation is None else f"{row.correlation:.3f}"
        out.append(
            f"| {row.metric} | {row.windows} | {row.mean_a:.4g} | {row.mean_b:.4g} | "
            f"{row.max_abs_diff:.3g} | {row.relative_diff:.3g} | {r} |"
        )
    return "\n".join(out) + "\n"


def format_eval_pairs(evals_a: list[Any], evals_b: list[Any], limit_env_steps: int | None) -> str:
    """A Markdown table of two runs' mean returns at the evaluation points both have.

    Up to ``limit_env_steps`` (all without it), in run A's order.

    >>> a = [{"env_steps": 0, "mean_return": 1.0}, {"env_steps": 1000, "mean_return": 2.5}]
    >>> print(format_eval_pairs(a, [{"env_steps": 1000, "mean_return": 3.0}], None))
    | env steps | return A | return B |
    | --- | --- | --- |
    | 1000 | 2.5 | 3.0 |
    """
    returns_b = {e["env_steps"]: e["mean_return"] for e in evals_b}
    lines = ["| env steps | return A | return B |", "| --- | --- | --- |"]
    for entry in evals_a:
        steps = entry["env_steps"]
        if steps in returns_b and (limit_env_steps is None or steps <= limit_env_steps):
            lines.append(f"| {steps} | {entry['mean_return']:.1f} | {returns_b[steps]:.1f} |")
    return "\n".join(lines)
