"""The command line's run options, generated from :class:`~pisac_bench.harness.run.config.RunConfig`.

Each field of ``RunConfig`` but the run's identity on the command line (agent, task, seed) is one
option, named after the field (``--eval-episodes``), with the field's docstring as its help and no
default of its own: an option not given takes ``RunConfig``'s default. Options whose values are env
steps read ``100k``-style numbers. Two fields have a shorter, established name: ``budget_env_steps``
is ``--env-steps`` and the ``env_overrides`` entry ``action_repeat`` also has ``--action-repeat``.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import dataclasses
import inspect
import json
import re
import textwrap
import types
import typing
from collections.abc import Iterator, Sequence
from typing import Any

from pisac_bench.harness.run.config import RunConfig, parse_env_steps
from pisac_bench.numerics import MODES

__all__ = [
    "add_run_options",
    "as_options",
    "field_docs",
    "key_values",
    "options_in_errors",
    "run_config_from_args",
]

#: Fields that the train and sweep commands take in their own way (positional or plural).
_IDENTITY = ("agent", "task", "seed")
#: Option names that differ from the field's.
_OPTION_NAMES = {"budget_env_steps": "--env-steps"}
#: Fields with a fixed set of values.
_CHOICES = {"numerics": MODES}


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass: the string literal under each field.

    Example:
        >>> field_docs(RunConfig)["eval_episodes"]
        'Episodes per evaluation (protocol: 10).'
    """
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, following in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[node.target.id] = " ".join(following.value.value.split())
    return docs


def _parse_value(text: str) -> object:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def key_values(pairs: Sequence[str], what: str) -> dict[str, object]:
    """``["bf16=true", "batch_size=128"]`` -> ``{"bf16": True, "batch_size": 128}`` (JSON values).

    Example:
        >>> key_values(["bf16=true", "lr=3e-4", "name=x"], "--agent-config")
        {'bf16': True, 'lr': 0.0003, 'name': 'x'}
    """
    out: dict[str, object] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"{what} entries are key=value (e.g. bf16=true), got {pair!r}")
        out[key.replace("-", "_")] = _parse_value(value)
    return out


def _env_steps(text: str) -> int:
    try:
        return parse_env_steps(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _option(name: str) -> str:
    return _OPTION_NAMES.get(name, "--" + name.replace("_", "-"))


def as_options(message: str) -> str:
    """``message``, a refusal of a ``RunConfig`` value, with each field it names as its option.

    Only a field that the message refuses (``NAME must be``) or asks for (``give NAME``) is renamed,
    so that the command line's errors name what to type.

    Example:
        >>> as_options("max_wall_s must be > 0 seconds, got 0.0")
        '--max-wall-s must be > 0 seconds, got 0.0'
        >>> as_options("finger-turn is not a benchmark task: give eval_every_env_steps explicitly")
        'finger-turn is not a benchmark task: give --eval-every-env-steps explicitly'
        >>> as_options("budget_env_steps must be an int >= 1, got 0")
        '--env-steps must be an int >= 1, got 0'
        >>> as_options("no protocol action repeat; pass action_repeat=N explicitly")
        'no protocol action repeat; pass --action-repeat N explicitly'
    """
    names = "|".join(f.name for f in dataclasses.fields(RunConfig) if f.name not in _IDENTITY)
    message = re.sub(rf"\b({names}) must be\b", lambda m: f"{_option(m[1])} must be", message)
    message = re.sub(rf"\bgive ({names})\b", lambda m: f"give {_option(m[1])}", message)
    return message.replace("pass action_repeat=N", "pass --action-repeat N")  # an env override


@contextlib.contextmanager
def options_in_errors() -> Iterator[None]:
    """Re-raise a ``ValueError`` of the block (same type) with its message :func:`as_options`."""
    try:
        yield
    except ValueError as error:
        error.args = (as_options(str(error)), *error.args[1:])
        raise


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """Add one option per ``RunConfig`` field (see the module docstring)."""
    hints = typing.get_type_hints(RunConfig)
    docs = field_docs(RunConfig)
    for item in dataclasses.fields(RunConfig):
        if item.name in _IDENTITY:
            continue
        hint, help_text = hints[item.name], docs.get(item.name, "")
        kwargs: dict[str, Any] = {"dest": item.name, "default": argparse.SUPPRESS, "help": help_text}
        if typing.get_origin(hint) in (typing.Union, types.UnionType):  # X | None
            hint = next(a for a in typing.get_args(hint) if a is not type(None))
        kind = typing.get_origin(hint) or hint
        if item.default not in (None, (), dataclasses.MISSING) and kind is not bool:
            kwargs["help"] += f" Default: {item.default}."
        if kind is bool:
            kwargs["action"] = "store_true"
        elif kind is dict:
            kwargs.update(nargs="*", metavar="KEY=VALUE")
        elif kind is tuple:
            kwargs.update(nargs="*", type=_env_steps, metavar="ENV_STEPS")
        elif item.name.endswith("_env_steps"):
            kwargs.update(type=_env_steps, metavar="ENV_STEPS")
        else:
            kwargs["type"] = kind
        if item.name in _CHOICES:
            kwargs["choices"] = _CHOICES[item.name]
        parser.add_argument(_option(item.name), **kwargs)
    parser.add_argument(
        "--action-repeat",
        type=int,
        default=None,
        help="the env_overrides entry action_repeat (off-protocol when it differs)",
    )


def run_config_from_args(args: argparse.Namespace, agent: str, task: str, seed: int) -> RunConfig:
    """The ``RunConfig`` of parsed options; options not given keep ``RunConfig``'s defaults."""
    given: dict[str, Any] = {}
    for item in dataclasses.fields(RunConfig):
        if item.name in _IDENTITY or not hasattr(args, item.name):
            continue
        value = getattr(args, item.name)
        if item.name in ("agent_config", "env_overrides"):
            value = key_values(value, _option(item.name))
        elif item.name == "video_env_steps":
            value = tuple(value)
        given[item.name] = value
    if getattr(args, "action_repeat", None) is not None:
        given["env_overrides"] = {**given.get("env_overrides", {}), "action_repeat": args.action_repeat}
    return RunConfig(agent=agent, task=task, seed=seed, **given)
