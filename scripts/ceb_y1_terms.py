"""A PI-SAC run's CEB terms on y0 and y1 over training, and what they imply about y1's code.

    python scripts/ceb_y1_terms.py RUN_DIR [--every-env-steps N | --at ENV_STEPS ...] [--objective ceb]

Reads the run record's ``metrics.jsonl`` (the windows of ``metrics_every_updates`` updates; the
pre-training windows are left out) and ``evals.json``, and prints one Markdown table: per chosen
window, the evaluation's mean return there, the I(Y;Z) and I(X;Z|Y) bounds on y0 (the stack 3
agent steps after x0) and y1 (one agent step later), and the KL from ``b(z|y0)`` to ``b(z|y1)``:

- *at least*: ``(sqrt(res1) - sqrt(res0))^2`` from the two residuals. With unit-variance heads
  a residual estimates ``KL(e || b) = |mean_e - mean_b|^2 / 2``, and the distances
  ``|mean_e - mean_b1| <= |mean_e - mean_b0| + |mean_b0 - mean_b1|`` add up in root mean square
  over a batch, so each update's batch means obey the bound exactly; on a window's means it holds
  as far as the terms vary little within the window (and up to the residuals' sampling noise);
- *measured*: ``KL_b_y0_b_y1_nats``, with CatGen's margin (the KL to the nearest other target of
  the batch, ``KL_b_y0_nearest_other_nats``) and the codes' size against the unit noise
  (``z_mean_rms``), where the run logged them (runs made after these diagnostics were added;
  ``pisac_bench/agents/latent_geometry.py``).

Exit status 2, with a message, for a folder that is not a PI-SAC run record.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any


def kl_shift_lower_bound(residual_y0: float, residual_y1: float) -> float:
    """``KL(b(z|y0) || b(z|y1)) >= (sqrt(res1) - sqrt(res0))^2`` (0 where res1 <= res0), in nats.

    >>> kl_shift_lower_bound(4.0, 9.0)
    1.0
    >>> kl_shift_lower_bound(9.0, 4.0)
    0.0
    """
    return max(0.0, math.sqrt(max(residual_y1, 0.0)) - math.sqrt(max(residual_y0, 0.0))) ** 2


def pick_windows(windows: list[dict[str, Any]], env_steps: list[int]) -> list[dict[str, Any]]:
    """Per requested env step, the last window ending at or before it (none before: skipped).

    >>> ws = [{"env_steps": 4200}, {"env_steps": 5000}, {"env_steps": 5800}]
    >>> [w["env_steps"] for w in pick_windows(ws, [4000, 5000, 5500, 9000])]
    [5000, 5000, 5800]
    """
    picked = []
    for target in env_steps:
        before = [w for w in windows if w["env_steps"] <= target]
        if before:
            picked.append(before[-1])
    return picked


def _cell(window: dict[str, Any], key: str, digits: int = 2) -> str:
    return f"{window[key]:.{digits}f}" if key in window else "not logged"


def table(run_dir: Path, env_steps: list[int] | None, every: int, objective: str) -> str:
    """The Markdown table of the chosen windows of one run record."""
    lines = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines() if line]
    p = f"{objective}/"
    needed = [f"{p}I_XZ_given_Y_y0_nats", f"{p}I_XZ_given_Y_y1_nats", f"{p}I_YZ_y1_nats"]
    windows = [w for w in lines if int(w.get("updates", 0)) > 0 and all(k in w for k in needed)]
    if not windows:
        raise ValueError(
            f"{run_dir}/metrics.jsonl has no training window with the y1 terms {needed}: "
            "not a PI-SAC run with forward smoothing (or its objective is not "
            f"{objective!r}; see --objective)"
        )
    if env_steps is None:
        last = windows[-1]["env_steps"]
        env_steps = list(range(every, last + 1, every))
        if not env_steps or env_steps[-1] != last:
            env_steps.append(last)
    evals = {e["env_steps"]: sum(e["returns"]) / len(e["returns"])
             for e in json.loads((run_dir / "evals.json").read_text())}  # fmt: skip
    out = [
        "| env steps | updates | eval return | I(Y;Z) y0 | I(Y;Z) y1 | I(X;Z\\|Y) y0 | I(X;Z\\|Y) y1 "
        "| KL(b0‖b1) at least | KL(b0‖b1) measured | margin (nearest other) | z mean rms |",
        "| " + " | ".join(["---"] * 11) + " |",
    ]
    for w in pick_windows(windows, env_steps):
        res0, res1 = w[f"{p}I_XZ_given_Y_y0_nats"], w[f"{p}I_XZ_given_Y_y1_nats"]
        ret = evals.get(w["env_steps"])
        out.append(
            f"| {w['env_steps']:,} | {int(w['updates']):,} | "
            f"{'none' if ret is None else f'{ret:.1f}'} | {_cell(w, f'{p}I_YZ_y0_nats')} | "
            f"{w[f'{p}I_YZ_y1_nats']:.2f} | {res0:.2f} | {res1:.2f} | "
            f"{kl_shift_lower_bound(res0, res1):.2f} | {_cell(w, f'{p}KL_b_y0_b_y1_nats')} | "
            f"{_cell(w, f'{p}KL_b_y0_nearest_other_nats')} | {_cell(w, f'{p}z_mean_rms')} |"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Print the table; exit status 2 for a folder that is not a PI-SAC run record."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--every-env-steps", type=int, default=10_000,
                        help="one row every N env steps, and the last window (default 10000)")  # fmt: skip
    parser.add_argument("--at", type=int, nargs="+", metavar="ENV_STEPS",
                        help="rows at these env steps instead")  # fmt: skip
    parser.add_argument("--objective", default="ceb", help="the metrics' prefix (default ceb)")
    args = parser.parse_args(argv)
    if args.every_env_steps <= 0:
        print("ceb_y1_terms.py: --every-env-steps must be positive", file=sys.stderr)
        return 2
    try:
        print(table(args.run_dir, args.at, args.every_env_steps, args.objective))
    except (OSError, ValueError, KeyError) as error:
        print(f"ceb_y1_terms.py: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
