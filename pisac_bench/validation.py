"""Checks that every option and name shares.

The one check of counts and sizes, so that every option says the same about ``2.5`` or ``-1``, and
the one "did you mean" hint of an unknown name.
"""

from __future__ import annotations

import difflib
import numbers
from collections.abc import Iterable

__all__ = ["did_you_mean", "positive_int"]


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


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """A hint naming the up to three ``choices`` closest to ``name``, or ``""`` when none is close.

    It goes straight after the unknown name, before the sentence that lists every choice.

    Example:
        >>> f"unknown task 'cheetah_run'{did_you_mean('cheetah_run', ['cheetah-run', 'walker-walk'])}."
        "unknown task 'cheetah_run' (did you mean 'cheetah-run'?)."
        >>> did_you_mean("xyz", ["cheetah-run"])
        ''
    """
    close = difflib.get_close_matches(name, list(choices), n=3, cutoff=0.5)
    return f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
