"""Mean ± std of scores: one rule for the std of a single value, one way to write it."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["format_mean_std", "format_number", "mean_std"]


def mean_std(values: Sequence[float]) -> tuple[float, float | None]:
    """Mean and sample std (ddof=1) of scores; the std of a single value is None (unknown).

    Example:
        >>> mean_std([800.0, 832.0])
        (816.0, 22.627416997969522)
        >>> mean_std([850.0])
        (850.0, None)
    """
    array = np.asarray(values, dtype=np.float64)
    if array.size == 0:
        raise ValueError("mean_std needs at least one value")
    return float(array.mean()), (float(array.std(ddof=1)) if array.size > 1 else None)


def format_number(value: float) -> str:
    """``816`` for integer values, else one decimal.

    Example:
        >>> format_number(816), format_number(812.34)
        ('816', '812.3')
    """
    return f"{value:.0f}" if float(value).is_integer() else f"{value:.1f}"


def format_mean_std(mean: float, std: float | None, *, decimals: int | None = None) -> str:
    """``mean ± std``, or the mean alone where the std is None (one value, or not reported).

    ``decimals`` None writes each number with :func:`format_number`; else with that many decimals.

    Example:
        >>> format_mean_std(975.64, 3.21), format_mean_std(978.6, None)
        ('975.6 ± 3.2', '978.6')
        >>> format_mean_std(816.4, 72.2, decimals=0)
        '816 ± 72'
    """

    def number(value: float) -> str:
        return format_number(value) if decimals is None else f"{value:.{decimals}f}"

    return number(mean) if std is None else f"{number(mean)} ± {number(std)}"
