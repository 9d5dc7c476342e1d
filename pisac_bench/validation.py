"""The one check of counts and sizes, so that every option says the same about ``2.5`` or ``-1``."""

from __future__ import annotations

import numbers

__all__ = ["positive_int"]


def positive_int(value: object, what: str, *, minimum: int = 1) -> int:
    """``value`` as an int, if it is a whole number (not a bool or a float) of at least ``minimum``.

    Raises:
        ValueError: naming ``what``, the bound, and the value given.

    Example:
        >>> positive_int(3, "eval_episodes")
        3
        >>> positive_int(0, "eval_workers", minimum=0)
        0
        >>> positive_int(2.5, "action_repeat")
        Traceback (most recent call last):
        ...
        ValueError: action_repeat must be an int >= 1, got 2.5
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < minimum:
        raise ValueError(f"{what} must be an int >= {minimum}, got {value!r}")
    return int(value)
