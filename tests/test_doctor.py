"""``pisac-bench doctor`` and what run records say about the machine."""

import json

from pisac_bench import doctor
from pisac_bench.cli import main
from pisac_bench.wrappers import make_env


def test_doctor_on_this_cpu_machine(capsys):
    assert main(["doctor"]) == 0
    out = capsys.readouterr().out
    assert "[ok  ] torch: " in out and "rendering: MUJOCO_GL=" in out and "c compiler" in out
    assert main(["doctor", "--json", "--no-render"]) == 0
    checks = {c["name"]: c for c in json.loads(capsys.readouterr().out)}
    assert checks["torch"]["status"] == "ok" and "rendering" not in checks


def test_a_driver_with_a_cpu_torch_is_a_failure_with_its_fix(monkeypatch, capsys):
    """What a GPU machine with the wrong torch would see (the driver faked, torch this CPU build)."""
    monkeypatch.setattr(doctor, "_nvidia_driver", lambda: "535.104.05")
    checks = {c.name: c for c in doctor.doctor_checks(render=False)}
    gpu = checks["gpu"]
    assert gpu.status == "fail" and "driver 535.104.05, but torch is a CPU build" in gpu.found
    assert "CUDA build" in gpu.fix and "pip install torch --index-url" in gpu.fix
    assert main(["doctor", "--no-render"]) == 1
    assert "fix: " in capsys.readouterr().out


def test_the_renderer_is_named_and_a_software_one_is_flagged_on_a_gpu_machine():
    env = make_env("cartpole-swingup", seed=0)
    env.reset()
    info = doctor.gl_info(env)
    env.close()
    assert info["mujoco_gl"] and info["renderer"]
    if info["software"]:  # this machine renders with Mesa's llvmpipe
        check = doctor._renderer_check(gpu=True)
        assert check.status == "warn" and "on the CPU" in check.found and "libnvidia-gl" in check.fix


def test_run_records_say_where_the_work_ran(tmp_path):
    from pisac_bench.harness.run.config import RunConfig
    from pisac_bench.harness.run.train import train

    config = RunConfig(
        agent="tests.agents.custom_agents:RandomStateAgent", task="cartpole-swingup",
        budget_env_steps=1000, initial_collect_agent_steps=100, eval_episodes=1,
    )  # fmt: skip
    train(config, tmp_path / "run", progress=False)
    record = json.loads((tmp_path / "run" / "config.json").read_text())
    assert record["compute"]["device"] == "cpu" and record["compute"]["torch"]
    assert "cuda" in record["compute"] and "cudnn" in record["compute"]
    assert record["compute"]["cpu"] == doctor.cpu_name() and record["compute"]["cpu_capability"]
    assert "mujoco_gl" in record["render"]
