"""Published per-seed learning curves beside the runs: each reference agent's seeds on a task.

The curves come as the long CSV of :mod:`pisac_bench.leaderboards.curves` (the repository keeps
the DrQ and DrQ-v2 ones in ``leaderboards/sources/reference_curves.csv``). Per reference agent and
task the report draws the mean over its seeds and the band from its lowest to its highest seed, on
the env steps that every one of its seeds evaluated, up to where the runs beside them reach.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pisac_bench.leaderboards.curves import Curves

__all__ = ["CurveBand", "curve_bands", "plot_curve_bands"]


@dataclass(frozen=True)
class CurveBand:
    """One reference agent's seeds on one task, at the env steps they all evaluated."""

    agent: str
    seeds: int
    env_steps: np.ndarray
    """``(P,)`` env steps, increasing."""
    mean: np.ndarray
    """``(P,)`` the mean over seeds of each seed's evaluation return (its episodes' mean)."""
    low: np.ndarray
    """``(P,)`` the lowest seed's."""
    high: np.ndarray
    """``(P,)`` the highest seed's."""


def _point_mean(value: list[float] | float) -> float:
    return float(np.mean(value)) if isinstance(value, list) else float(value)


def curve_bands(
    curves: Curves, task: str, up_to_env_steps: int, agents: Sequence[str] | None = None
) -> list[CurveBand]:
    """The :class:`CurveBand` of each agent of ``curves`` on ``task`` (``agents``: these only).

    Points past ``up_to_env_steps``, and points that not every seed of the agent has, are left
    out; an agent left with no point is too. Sorted by agent.

    Example:
        >>> curves = {("DrQ", "cheetah-run", 0): {0: 10.0, 8000: [100.0, 200.0], 16000: 400.0},
        ...           ("DrQ", "cheetah-run", 1): {0: 30.0, 8000: 50.0},
        ...           ("DrQ", "walker-walk", 0): {0: 1.0}}
        >>> (band,) = curve_bands(curves, "cheetah-run", up_to_env_steps=20000)
        >>> band.seeds, band.env_steps.tolist(), band.mean.tolist()
        (2, [0, 8000], [20.0, 100.0])
        >>> band.low.tolist(), band.high.tolist()
        ([10.0, 50.0], [30.0, 150.0])
    """
    by_agent: dict[str, list[dict[int, float]]] = defaultdict(list)
    for (agent, curve_task, _seed), curve in sorted(curves.items()):
        if curve_task == task and (agents is None or agent in agents):
            by_agent[agent].append({s: _point_mean(v) for s, v in curve.items() if s <= up_to_env_steps})
    bands = []
    for agent, seeds in sorted(by_agent.items()):
        common = sorted(set.intersection(*(set(seed) for seed in seeds)))
        if not common:
            continue
        values = np.array([[seed[s] for s in common] for seed in seeds])  # (seeds, P)
        bands.append(
            CurveBand(
                agent,
                len(seeds),
                np.array(common),
                values.mean(axis=0),
                values.min(axis=0),
                values.max(axis=0),
            )
        )
    return bands


def plot_curve_bands(ax: Any, bands: Sequence[CurveBand]) -> None:
    """Each band as a dashed mean line over a light band from the lowest to the highest seed."""
    for band in bands:
        (line,) = ax.plot(
            band.env_steps,
            band.mean,
            linestyle="--",
            linewidth=1,
            label=f"{band.agent} ({band.seeds} seeds: mean, lowest to highest)",
        )
        ax.fill_between(band.env_steps, band.low, band.high, color=line.get_color(), alpha=0.08)
