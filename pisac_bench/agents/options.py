"""Agent options (``--agent-config KEY=VALUE``) checked against the fields of a config dataclass.

Each value must have its field's type: a bool is ``true``/``false``; an int is a whole number of at
least 1 (sizes and counts); a float a finite number; a tuple a list of its length (``[-10, 2]``) or,
for ``tuple[int, ...]``, a non-empty list of sizes; ``X | None`` also takes ``null``. Ranges that
depend on the field (a learning rate > 0, a discount in (0, 1]) are the config's own
``__post_init__``. Every problem is named in one ``ValueError``, before any run directory exists.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any

__all__ = ["config_from_options", "in_range"]


def _check(value: Any, hint: Any) -> tuple[Any, str | None]:
    """``(value, None)`` with lists made tuples, or ``(value, what it should be)``."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None, None
        (inner,) = [a for a in args if a is not type(None)]
        value, problem = _check(value, inner)
        return value, (problem + " or null" if problem else None)
    if hint is bool:
        return value, None if isinstance(value, bool) else "true or false"
    if hint is int:
        ok = isinstance(value, int) and not isinstance(value, bool) and value >= 1
        return value, None if ok else "a whole number >= 1"
    if hint is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        return (float(value) if ok else value), None if ok else "a finite number"
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            return value, "a list " + ("of sizes" if args[-1] is Ellipsis else f"of {len(args)} numbers")
        items = args[:1] * len(value) if args[-1] is Ellipsis else args
        if not value or len(items) != len(value):
            wanted = "a non-empty list" if args[-1] is Ellipsis else f"a list of {len(args)} values"
            return value, f"{wanted}, got {len(value)}"
        checked = [_check(v, h) for v, h in zip(value, items, strict=True)]
        problems = [p for _, p in checked if p]
        return tuple(v for v, _ in checked), (f"a list of {problems[0]}s" if problems else None)
    return value, None


def config_from_options(cls: type, options: dict[str, Any]) -> Any:
    """Build config dataclass ``cls`` from agent options, each checked against its field's type.

    Raises:
        ValueError: unknown option names, values of the wrong type, or out of the field's range;
            all of them in one message that says what each should be.

    Example:
        >>> from pisac_bench.agents.sac import SACConfig
        >>> config_from_options(SACConfig, {"bf16": True, "hidden": [64, 64]}).hidden
        (64, 64)
        >>> config_from_options(SACConfig, {"bf16": "maybe", "batch_size": -1})
        Traceback (most recent call last):
        ...
        ValueError: SACConfig options: bf16='maybe' must be true or false; batch_size=-1 must be a whole number >= 1
    """
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(options) - set(names))
    if unknown:
        raise ValueError(f"unknown {cls.__name__} options {unknown}; known: {sorted(names)}")
    values, problems = {}, []
    for key, value in options.items():
        values[key], problem = _check(value, hints[key])
        if problem:
            problems.append(f"{key}={value!r} must be {problem}")
    if problems:
        raise ValueError(f"{cls.__name__} options: {'; '.join(problems)}")
    return cls(**values)


def in_range(config: Any, **bounds: tuple[float, float, bool]) -> None:
    """Check fields of ``config`` against ``(low, high, low_inclusive)`` bounds (high inclusive).

    Raises:
        ValueError: naming every field out of its range.
    """
    problems = []
    for name, (low, high, low_inclusive) in bounds.items():
        value = getattr(config, name)
        above = value >= low if low_inclusive else value > low
        if not (above and value <= high):
            problems.append(
                f"{name}={value!r} must be in {'[' if low_inclusive else '('}{low:g}, {high:g}]"
            )
    if problems:
        raise ValueError(f"{type(config).__name__} options: {'; '.join(problems)}")
