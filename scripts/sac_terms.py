"""The SAC side of runs side by side: critic loss, Q, temperature and entropy at chosen env steps.

    python scripts/sac_terms.py RUN_DIR [RUN_DIR ...] [--at ENV_STEPS ...]

For each run record (any agent that logs SAC's terms: pisac, sac, state-sac) and each requested env
step, the last training window of ``metrics.jsonl`` that ends at or before it (the windows of
``metrics_every_updates`` updates; the pre-training windows are left out) and the evaluation's mean
return there, as one Markdown table:

- ``critic loss`` is ``0.5 * (MSE1 + MSE2)`` of the twin critics against their TD targets, so its
  square root is the root mean square TD error, in the units of the return (reward per agent step,
  summed over the action repeat);
- ``TD rms / Q1``: that error as a share of the critic's own value estimate on the batch, which says
  how well the critic fits its targets whatever the task's reward scale;
- ``entropy - target``: the policy's entropy (nats, on the batch) less SAC's target ``-dim(A)/2``
  (or the run's own ``target_entropy``): the temperature falls while it is positive and rises while
  it is negative.

Exit status 2, with a message, for a folder that is not a run record or logged none of these terms.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from pisac_bench.harness.records.run_record import RunRecord, RunRecordError

DEFAULT_AT_ENV_STEPS = [10_000, 20_000, 40_000, 60_000, 100_000]
NEEDED = ("loss/critic", "train/q1", "train/alpha", "train/entropy")


def last_window_by(windows: list[dict[str, Any]], env_steps: int) -> dict[str, Any] | None:
    """The last window ending at or before ``env_steps`` (None before the first).

    >>> last_window_by([{"env_steps": 4200}, {"env_steps": 5000}], 4999)
    {'env_steps': 4200}
    >>> last_window_by([{"env_steps": 4200}], 4000) is None
    True
    """
    before = [w for w in windows if w["env_steps"] <= env_steps]
    return before[-1] if before else None


def target_entropy(task: str, agent_config: dict[str, Any]) -> float:
    """SAC's entropy target for a run: its ``target_entropy`` option, else ``-dim(A)/2`` (nats)."""
    if agent_config.get("target_entropy") is not None:
        return float(agent_config["target_entropy"])
    from dm_control import suite  # after pisac_bench, which chooses MuJoCo's GL backend

    domain, _, task_name = task.partition("-")  # any suite task, on the protocol's table or not
    env = suite.load(domain, task_name)
    try:
        return -float(env.action_spec().shape[0]) / 2.0
    finally:
        env.close()


def td_rms(critic_loss: float) -> float:
    """``sqrt(critic_loss)``: the root mean square TD error of ``0.5 * (MSE1 + MSE2)``, in return units.

    >>> td_rms(9.0)
    3.0
    """
    return math.sqrt(max(critic_loss, 0.0))


def rows(run_dir: Path, at_env_steps: list[int]) -> list[list[str]]:
    """One table row per requested env step that the run has reached.

    Raises:
        ValueError: the run logged no training window with SAC's terms.
        RunRecordError, OSError: the record cannot be read (the message names the file).
    """
    record = RunRecord(run_dir)
    config = record.config()["config"]
    windows = [w for w in record.metrics() if w["updates"] > 0 and all(k in w for k in NEEDED)]
    if not windows:
        raise ValueError(f"{run_dir}/metrics.jsonl has no training window with {list(NEEDED)}")
    evals = {e["env_steps"]: e["mean_return"] for e in record.evals()}
    reached = max(max(evals, default=0), windows[-1]["env_steps"])
    target = target_entropy(config["task"], config.get("agent_config") or {})
    name = f"{config['agent']} {config['task']} seed {config['seed']}"
    out = []
    for wanted in at_env_steps:
        window = last_window_by(windows, wanted)
        if window is None or wanted > reached:
            continue  # before training, or past where the run has got to
        loss, q1 = window["loss/critic"], window["train/q1"]
        error = td_rms(loss)
        mean_return = evals.get(wanted)
        out.append([
            name, f"{wanted}", f"{window['env_steps']}", f"{window['updates']}",
            "-" if mean_return is None else f"{mean_return:.1f}",
            f"{loss:.3g}", f"{error:.2f}", f"{q1:.3g}",
            f"{error / abs(q1) if q1 else math.nan:.3f}", f"{window['train/alpha']:.3f}",
            f"{window['train/entropy'] - target:+.2f}",
        ])  # fmt: skip
    return out


HEADER = [
    "run", "env steps", "window to env steps", "updates", "eval mean return", "critic loss", "TD rms", "Q1",
    "TD rms / Q1", "temperature", "entropy - target (nats)",
]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """The command; 0 on success, 2 on a run it cannot read."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories")
    parser.add_argument(
        "--at", nargs="+", type=int, default=DEFAULT_AT_ENV_STEPS, metavar="ENV_STEPS",
        help=f"env steps to read (default {' '.join(map(str, DEFAULT_AT_ENV_STEPS))})",
    )  # fmt: skip
    args = parser.parse_intermixed_args(argv)
    table = []
    for run_dir in args.runs:
        try:
            table.extend(rows(run_dir, args.at))
        except (OSError, ValueError, KeyError, RunRecordError) as err:
            print(f"error: {run_dir}: {err}", file=sys.stderr)
            return 2
    print("| " + " | ".join(HEADER) + " |")
    print("|" + " --- |" * len(HEADER))
    for row in table:
        print("| " + " | ".join(row) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
