"""The run context an agent is told (phase, counters, protocol values) and the fractional update rate.

The oracle is the loop's rule written out by hand: per agent step act -> env step -> store ->
updates; the collection's agent steps are random (no ``act``); the pre-training follows the
collection's last agent step; evaluations at every ``eval_every_env_steps``.
"""

import functools

import pytest

from pisac_bench.agents.checks import AgentError
from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.run.check_agent import check_agent
from pisac_bench.harness.run.train import train as train_on
from tests.fakes import make_fake_env, small_run_config

M = "tests.agents.custom_agents"
train = functools.partial(train_on, env_factory=make_fake_env)
COLLECT, AR, BUDGET, EVAL_EPISODES = 100, 4, 4000, 2


def _config(**kw):
    """:func:`small_run_config` with the context-recording agent at seed 0, 100 random agent steps,
    the protocol's updates per agent step at batch 8."""
    base = dict(
        agent=f"{M}:ContextRecordingAgent",
        seed=0,
        initial_collect_agent_steps=COLLECT,
        updates_per_agent_step=None,
        agent_config={"batch_size": 8},
        device=None,
    )
    return small_run_config(**{**base, **kw})


@pytest.fixture
def seen(monkeypatch):
    """The run's agents (one per invocation), as each run closes."""
    from pisac_bench.harness.run.setup import Run

    agents = []
    original_close = Run.close

    def spy_close(self):
        agents.append(self.built.agent)
        original_close(self)

    monkeypatch.setattr(Run, "close", spy_close)
    return agents


def _expected_log(per, every, start_agent_steps=0):
    """The calls and what the context says at each, from ``start_agent_steps`` to the budget."""
    log, updates, pretrained = [], 0, 0
    episode_agent_steps = 1000 // AR

    def evaluation(agent_steps):
        for _ in range(EVAL_EPISODES * episode_agent_steps):
            log.append(
                (
                    "eval_act",
                    "evaluation",
                    agent_steps * AR,
                    agent_steps,
                    max(0, agent_steps - COLLECT),
                    updates,
                    pretrained,
                )
            )

    if start_agent_steps == 0:
        evaluation(0)
    else:
        pretrained = 7
        updates = ((start_agent_steps - COLLECT) // every) * per
    for agent_steps in range(start_agent_steps, BUDGET // AR):
        training = agent_steps - COLLECT
        if agent_steps >= COLLECT:  # the agent acts (the collection is random)
            log.append(("act", "training", agent_steps * AR, agent_steps, training, updates, pretrained))
        done = agent_steps + 1
        if done == COLLECT:
            for _ in range(7):
                log.append(("pretrain_update", "pretraining", done * AR, done, 0, 0, pretrained))
                pretrained += 1
        elif done > COLLECT and (done - COLLECT) % every == 0:
            for _ in range(per):
                log.append(("update", "training", done * AR, done, done - COLLECT, updates, pretrained))
                updates += 1
        if done * AR % 1000 == 0:
            evaluation(done)
    return log, updates


def test_the_context_follows_every_phase_and_counter(tmp_path, seen):
    summary = train(_config(), tmp_path / "run")
    (agent,) = seen
    expected, updates = _expected_log(per=2, every=1)  # cartpole-swingup: 2 updates per agent step
    assert len(agent.bound) == 1 and agent.run_context is agent.bound[0]
    assert agent.log == expected
    assert summary["updates"] == updates == (BUDGET // AR - COLLECT) * 2
    protocol = agent.run_context.protocol
    assert (protocol.task, protocol.action_repeat, protocol.initial_collect_agent_steps) == (
        "cartpole-swingup",
        4,
        COLLECT,
    )
    assert (protocol.pretrain_updates, protocol.updates_per_agent_step) == (7, 2)
    assert protocol.updates_every_agent_steps == 1 and protocol.eval_every_env_steps == 1000
    assert protocol.budget_env_steps == BUDGET and protocol.budget_agent_steps == 1000
    assert "eval_episodes 2 != protocol 10" in protocol.off_protocol_reasons


def test_an_update_every_k_agent_steps_is_counted_recorded_and_off_protocol(tmp_path, seen):
    config = _config(updates_per_agent_step=1, updates_every_agent_steps=3)
    summary = train(config, tmp_path / "run")
    (agent,) = seen
    expected, updates = _expected_log(per=1, every=3)
    assert agent.log == expected
    assert summary["updates"] == updates == (BUDGET // AR - COLLECT) // 3 == 300
    record = RunRecord(tmp_path / "run")
    assert record.config()["resolved"]["updates_every_agent_steps"] == 3
    assert record.config()["identity"]["updates_every_agent_steps"] == 3
    reasons = record.config()["off_protocol_reasons"]
    assert "updates_every_agent_steps 3 != protocol 1" in reasons
    assert [e["updates"] for e in record.evals()] == [0, 50, 133, 216, 300]
    # The default keeps the identity of records made before the option existed.
    assert "updates_every_agent_steps" not in _config().identity()


def test_a_resumed_run_binds_a_context_that_reads_the_restored_counters(tmp_path, seen):
    stopped = train(_config(max_wall_s=1e-3), tmp_path / "run")
    assert stopped["status"] == "running" and stopped["env_steps"] == 1000
    resumed = train(_config(), tmp_path / "run")
    assert resumed["status"] == "finished"
    first, second = seen
    expected, _ = _expected_log(per=2, every=1, start_agent_steps=1000 // AR)
    assert second.log == expected
    assert second.run_context.agent_steps == BUDGET // AR
    assert first.log[-1][3] == 1000 // AR  # the first invocation stopped at the episode end


def test_a_budget_before_the_first_update_point_is_refused(tmp_path):
    # The collection ends at 400 env steps; every 3 agent steps puts the first update at 412.
    config = _config(budget_env_steps=408, updates_every_agent_steps=3)
    with pytest.raises(ValueError, match=r"before the first update point.*at least 412"):
        train(config, tmp_path / "run")
    assert not (tmp_path / "run").exists()
    with pytest.raises(ValueError, match="updates_every_agent_steps must be"):
        train(_config(updates_every_agent_steps=0), tmp_path / "run")


def test_an_agent_whose_binding_raises_is_an_agent_error_before_anything_is_written(tmp_path):
    with pytest.raises(AgentError, match="bind_run_context raised RuntimeError: this agent wants"):
        train(_config(agent=f"{M}:RaisingBindAgent"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_check_agent_binds_the_context_and_keeps_it_current():
    from tests.agents.custom_agents import ContextRecordingAgent

    report = check_agent(
        f"{M}:ContextRecordingAgent",
        "cartpole-swingup",
        random_agent_steps=20,
        agent_steps=3,
        agent_config={"batch_size": 4},
        env_factory=make_fake_env,
    )
    assert report.binds_run_context
    agent = ContextRecordingAgent.instances[-1]
    # The check's own run: 20 random agent steps, then act, step, update (action repeat 4).
    expected = []
    for step in (20, 21, 22):
        expected.append(("act", "training", 4 * step, step, step - 20, step - 20, 0))
        expected.append(("update", "training", 4 * step + 4, step + 1, step - 19, step - 20, 0))
    expected.append(("eval_act", "evaluation", 92, 23, 3, 3, 0))
    assert agent.log == expected
    assert agent.run_context.protocol.initial_collect_agent_steps == 20
    assert agent.run_context.protocol.action_repeat == 4
    plain = check_agent(f"{M}:RandomStateAgent", env_factory=make_fake_env)
    assert plain.binds_run_context  # the base class takes it
    with pytest.raises(AgentError, match="bind_run_context raised"):
        check_agent(f"{M}:RaisingBindAgent", env_factory=make_fake_env)
