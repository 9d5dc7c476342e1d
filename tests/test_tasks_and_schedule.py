import dataclasses

import pytest

from pisac_bench.harness import EvalSchedule, agent_steps_to_env_steps, env_steps_to_agent_steps
from pisac_bench.tasks import TASKS, get_task, protocol_hash

# The protocol table of the PI-SAC paper (appendix A, Table 1), typed in again as the independent oracle.
TABLE = """
cartpole-swingup 4 1000 5000 2 1000 816 72
cartpole-balance_sparse 2 1000 5000 2 1000 1000 0
reacher-easy 4 1000 5000 1 1000 758 167
ball_in_cup-catch 4 1000 5000 2 1000 933 16
finger-spin 1 10000 0 2 1000 957 45
cheetah-run 4 10000 10000 4 2500 460 93
walker-walk 2 10000 10000 2 2500 514 89
walker-stand 2 10000 10000 2 2500 942 21
hopper-stand 2 10000 10000 2 2500 97 147
"""


def test_table_matches_design():
    rows = [line.split() for line in TABLE.strip().splitlines()]
    assert list(TASKS) == [r[0] for r in rows]
    for name, ar, collect, pretrain, gs, every, mean, std in rows:
        spec = TASKS[name]
        assert (spec.action_repeat, spec.initial_collect_agent_steps) == (int(ar), int(collect))
        assert (spec.ceb_pretrain_updates, spec.updates_per_agent_step) == (int(pretrain), int(gs))
        assert spec.eval_every_env_steps == int(every)
        assert spec.paper_pisac_100k == (float(mean), float(std))
        assert spec.camera_id == 0
    with_500k = {n: s.paper_pisac_500k for n, s in TASKS.items() if s.paper_pisac_500k}
    assert with_500k == {
        "reacher-easy": (950, 45),
        "cheetah-run": (801, 23),
        "walker-walk": (946, 18),
        "hopper-stand": (821, 166),
    }


def test_unknown_task_names_closest():
    with pytest.raises(ValueError, match="did you mean 'walker-walk'"):
        get_task("walker_walk")
    with pytest.raises(ValueError, match="unknown task 'pong'"):
        get_task("pong")


def test_protocol_hash_is_stable_and_sensitive(monkeypatch):
    h = protocol_hash()
    assert h == protocol_hash() and len(h) == 16
    changed = dict(TASKS)
    changed["cheetah-run"] = dataclasses.replace(TASKS["cheetah-run"], action_repeat=8)
    monkeypatch.setattr("pisac_bench.tasks.TASKS", changed)
    assert protocol_hash() != h


@pytest.mark.parametrize("task", list(TASKS))
def test_schedule_for_every_task(task):
    spec = TASKS[task]
    schedule = EvalSchedule.for_task(spec, budget_env_steps=500_000)
    points = list(schedule.env_steps())
    every = spec.eval_every_env_steps
    assert points[0] == 0 and points[-1] == 500_000
    assert points == [k * every for k in range(500_000 // every + 1)]
    assert 100_000 in points and 500_000 in points
    assert schedule.milestones_env_steps() == (100_000, 500_000)
    assert all(schedule.is_eval_point(p) for p in points)
    assert not schedule.is_eval_point(every // 2) and not schedule.is_eval_point(500_000 + every)
    assert schedule.agent_steps_at(100_000) * spec.action_repeat == 100_000
    short = EvalSchedule.for_task(spec, budget_env_steps=100_000)
    assert short.milestones_env_steps() == (100_000,)
    assert len(list(short.env_steps())) == 100_000 // every + 1


def test_unit_conversion():
    assert agent_steps_to_env_steps(25_000, 4) == 100_000
    assert env_steps_to_agent_steps(100_000, 4) == 25_000
    with pytest.raises(ValueError, match="not a whole number of agent steps"):
        env_steps_to_agent_steps(1001, 4)
    with pytest.raises(ValueError):
        agent_steps_to_env_steps(-1, 2)


def test_bad_schedules():
    with pytest.raises(ValueError, match="does not divide"):
        EvalSchedule(3000, 100_000, 4)
    with pytest.raises(ValueError, match="not a whole number"):
        EvalSchedule(1000, 100_002, 4)
    with pytest.raises(ValueError, match=">= 1"):
        EvalSchedule(0, 100_000, 4)


def test_the_representation_protocol_changes_three_settings_on_every_task():
    from pisac_bench.tasks import task_table

    table = task_table("representation")
    assert list(table) == list(TASKS)
    for name, spec in table.items():
        main = TASKS[name]
        assert (spec.action_repeat, spec.initial_collect_agent_steps, spec.ceb_pretrain_updates) == (
            2,
            1000,
            0,
        )
        assert spec.updates_per_agent_step == main.updates_per_agent_step
        assert spec.eval_every_env_steps == main.eval_every_env_steps
        assert spec.paper_pisac_100k is None and spec.paper_pisac_500k is None
    assert protocol_hash("representation") != protocol_hash()
    with pytest.raises(
        ValueError, match="unknown protocol 'dreamer'; the protocols are: pisac, representation"
    ):
        task_table("dreamer")


def test_env_settings_of_the_representation_protocol():
    from pisac_bench.wrappers import resolve_env_settings

    settings = resolve_env_settings("cheetah-run", protocol="representation")
    assert (
        settings.action_repeat == 2
        and settings.off_protocol_reasons == ()
        and settings.protocol == "representation"
    )
    assert resolve_env_settings(
        "cheetah-run", protocol="representation", action_repeat=4
    ).off_protocol_reasons == ("action_repeat 4 != protocol 2",)
    # The variant's action repeat holds for tasks outside the table too (still off-protocol there).
    other = resolve_env_settings("cartpole-balance", protocol="representation")
    assert other.action_repeat == 2 and other.off_protocol_reasons == (
        "task cartpole-balance is not a benchmark task",
    )
    with pytest.raises(ValueError, match="pass action_repeat=N explicitly"):
        resolve_env_settings("cartpole-balance")
