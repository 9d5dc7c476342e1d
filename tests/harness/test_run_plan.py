"""``plan_run``: a config resolved before anything is built, checked against the task table."""

import dataclasses

import pytest

from pisac_bench import seeding
from pisac_bench.agents import registry
from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.plan import plan_run
from pisac_bench.harness.run.train import train
from pisac_bench.tasks import TASKS, WRAPPER_SETTINGS
from tests.fakes import make_fake_env


def test_the_plan_holds_the_task_tables_values_and_is_frozen():
    plan = plan_run(RunConfig("pisac", "cheetah-run", seed=2))
    spec = TASKS["cheetah-run"]
    resolved = plan.resolved
    assert plan.agent_class.__name__ == "PISAC" and plan.obs_kind == "pixels"
    assert plan.agent_class_name == "pisac_bench.agents.pisac:PISAC"
    assert plan.env_settings.action_repeat == resolved.action_repeat == spec.action_repeat
    assert resolved.initial_collect_agent_steps == spec.initial_collect_agent_steps
    assert resolved.updates_per_agent_step == spec.updates_per_agent_step
    assert resolved.eval_every_env_steps == spec.eval_every_env_steps
    assert resolved.off_protocol_reasons == ()
    assert plan.schedule.budget_env_steps == 100_000 and plan.video_env_steps == frozenset()
    assert (plan.train_env_seed, plan.agent_seed) == (seeding.train_env_seed(2), seeding.agent_seed(2))
    assert plan.config.eval_episodes == WRAPPER_SETTINGS["eval_episodes"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.obs_kind = "states"  # type: ignore[misc]
    with pytest.raises(TypeError):
        plan.env_kwargs["frame_stack"] = 4  # type: ignore[index]


def test_only_the_agents_own_pretraining_waits_for_the_built_agent():
    plan = plan_run(RunConfig("pisac", "cartpole-swingup", pretrain_updates=3))
    assert plan.resolved.pretrain_updates == 3 and plan.resolved.off_protocol_reasons == ()
    final = plan.resolved_for(5000)  # what PI-SAC asks for cartpole (the task's CEB steps)
    assert final.pretrain_updates == 3
    assert final.off_protocol_reasons == ("pretrain_updates 3 != agent's 5000",)
    assert dataclasses.replace(final, off_protocol_reasons=()) == plan.resolved


def test_a_budget_inside_the_collection_is_refused_unless_asked_for():
    config = RunConfig("state-sac", "cartpole-swingup", budget_env_steps=4000)
    with pytest.raises(ValueError, match="ends inside the initial random collection"):
        plan_run(config)
    assert plan_run(config, collection_only=True).config is config


def test_a_run_resolves_its_agent_class_once(tmp_path, monkeypatch):
    calls = []
    original = registry.resolve_agent_class

    def counting(name):
        calls.append(name)
        return original(name)

    monkeypatch.setattr(registry, "resolve_agent_class", counting)
    config = RunConfig(
        "tests.agents.custom_agents:RandomStateAgent",
        "cartpole-swingup",
        budget_env_steps=2000,
        initial_collect_agent_steps=100,
        eval_episodes=1,
        torch_threads=1,
    )
    summary = train(config, tmp_path / "run", env_factory=make_fake_env, progress="off")
    assert summary["status"] == "finished" and calls == [config.agent]
    recorded = RunRecord(tmp_path / "run").config()
    assert recorded["agent_class"] == plan_run(config).agent_class_name
