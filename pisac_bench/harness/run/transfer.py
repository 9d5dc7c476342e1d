"""Task transfer: a run that starts from another run's frozen representation.

``--init-representation SOURCE_RUN_DIR`` (``RunConfig.init_representation``): the source is a run
directory of a Representation PI-SAC agent (``pisac-rep-*``) with a checkpoint, on a task of the
same domain (the same dynamics: cartpole-balance -> cartpole-swingup, walker-stand -> walker-walk).
The new run's agent, a ``pisac-rep-*`` agent too, is built with ``frozen_representation=true``,
loads the source's conv encoder and ``z_e^det`` heads at its start and trains only its actor,
critics and temperature. Which source it came from and what is frozen is in the new run's
``config.json`` (``init_representation``) and in its leaderboard entries.

Every check runs before the new run writes a file; a resumed run keeps the frozen weights of its
own checkpoint and the source record of its ``config.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pisac_bench.agents.registry import resolve_agent_class
from pisac_bench.agents.representation import RepresentationPISAC
from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.records.types import ConfigRecord
from pisac_bench.harness.run.checkpoint import has_checkpoint, load_checkpoint, state_sha256
from pisac_bench.harness.run.config import RunConfig

__all__ = ["check_source", "check_target", "frozen_agent_config", "load_source_representation"]


def _domain(task: str) -> str:
    return task.split("-", 1)[0]


def frozen_agent_config(config: RunConfig) -> dict[str, Any]:
    """The agent options of a run: with a source representation, ``frozen_representation=true``.

    Raises:
        ValueError: the options ask for ``frozen_representation=false`` beside a source.
    """
    if config.init_representation is None:
        return config.agent_config
    if config.agent_config.get("frozen_representation", True) is not True:
        raise ValueError(
            "--init-representation freezes the loaded representation: drop "
            "frozen_representation=false from --agent-config"
        )
    return {**config.agent_config, "frozen_representation": True}


def check_target(config: RunConfig, agent_class: type) -> None:
    """Refuse a run whose agent cannot start from a frozen representation (before it is built).

    ``agent_class`` is the class ``config.agent`` names.

    Raises:
        ValueError: the agent is not a Representation PI-SAC agent.
    """
    if config.init_representation is None:
        return
    if not issubclass(agent_class, RepresentationPISAC):
        raise ValueError(
            f"--init-representation {config.init_representation}: agent {config.agent} cannot start "
            "from a frozen representation; use a Representation PI-SAC agent (pisac-rep-both "
            "trains its actor and critic on it)"
        )


def check_source(config: RunConfig) -> tuple[RunRecord, ConfigRecord]:
    """The source run's record and ``config.json``, once it is known to be a usable source.

    Raises:
        ValueError: no run record or checkpoint there, a source agent without an observation-only
            representation, or another domain.
    """
    assert config.init_representation is not None
    where = f"--init-representation {config.init_representation}"
    record = RunRecord(Path(config.init_representation))
    if not record.exists():
        raise ValueError(f"{where}: no run record there (config.json missing); name a run directory")
    source = record.config()
    agent, task = source["config"]["agent"], source["config"]["task"]
    if not issubclass(resolve_agent_class(agent), RepresentationPISAC):
        raise ValueError(
            f"{where}: its agent {agent} has no representation of the observation alone; "
            "train the source with a Representation PI-SAC agent (pisac-rep-actor, pisac-rep-critic, "
            "pisac-rep-both or pisac-rep-critic-grads)"
        )
    if _domain(task) != _domain(config.task):
        raise ValueError(
            f"{where}: the source learned {task}, and {config.task} has other dynamics; transfer "
            f"needs a task of the same domain ({_domain(task)}-*)"
        )
    if not has_checkpoint(record.checkpoint_dir):
        raise ValueError(
            f"{where}: the source has no checkpoint ({record.checkpoint_dir}); its representation "
            "is in the checkpoint, which stays on the machine that trained it (never committed)"
        )
    return record, source


def load_source_representation(config: RunConfig, agent: Any) -> dict[str, Any]:
    """Load the source's representation into ``agent``; returns the record of the source.

    The record: the source's run directory, agent, agent class, task, seed, protocol and agent
    options; the env steps of its checkpoint and the digest of its agent state; the frozen modules.

    Raises:
        ValueError: as :func:`check_source`, or the representation does not fit the agent (other
            observation shapes or encoder sizes); the agent is left as it was.
        CheckpointError: the source's checkpoint is damaged.
    """
    record, source = check_source(config)
    state, _ = load_checkpoint(record.checkpoint_dir)
    try:
        frozen = agent.load_representation(state["agent"])
    except ValueError as error:
        raise ValueError(f"--init-representation {record.dir}: {error}") from None
    return {
        "run_dir": str(record.dir),
        "agent": source["config"]["agent"],
        "agent_class": source.get("agent_class", ""),
        "task": source["config"]["task"],
        "seed": int(source["config"]["seed"]),
        "protocol": source.get("protocol", {}),
        "agent_config": source["config"].get("agent_config", {}),
        "env_steps": int(state["loop"]["env_steps"]),
        "agent_state_sha256": state_sha256(state["agent"]),
        "frozen": frozen,
    }
