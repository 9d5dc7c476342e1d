"""Reproducibility on CPU (``tox -e repro``, marker ``repro``): determinism, a golden record, the
protocol hash.

- Determinism: the same seeded short runs (state-sac; sac and pisac from pixels at a tiny budget) run
  twice give identical records: every evaluation return and the digest of the final agent state.
- Golden record: ``tests/repro/golden/`` holds the record of a short seeded state-sac run; a fresh run
  of :data:`GOLDEN` must reproduce its evaluations and final-state digest exactly. A mismatch prints
  what differs and the package versions behind each side. Regenerate it (after a deliberate change,
  and say so in the changelog) with ``python -m tests.repro.test_repro --regenerate fast`` (on the
records' kind of CPU) or ``--regenerate portable`` (anywhere).
- A committed record: the first 8000 env steps of a 100k state-sac run in ``results/state-sac``
  (``pisac-bench verify``) are reproduced bit for bit; a failure names the versions that differ.
- Records in portable numerics (:mod:`pisac_bench.numerics`): a golden record
  (``golden/state-sac-cartpole-swingup-portable``) and the committed portable 100k record of
  ``results/state-sac-portable`` are reproduced on *any* x86-64 CPU with AVX2, with no ``xfail``.
- The records in fast numerics (the original golden record and ``results/state-sac``, kept as they
  were) hold on the kind of CPU that made them (an Intel CPU with torch's AVX512 kernels);
  elsewhere float32 rounds differently and they are expected failures (``xfail``).
- The protocol hash is the one of protocol 1.0.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pisac_bench.agents.device import bf16_emulation
from pisac_bench.doctor import compute_info, cpu_label
from pisac_bench.harness.records.run_record import RunRecord
from pisac_bench.harness.run.config import RunConfig
from pisac_bench.harness.run.train import train
from pisac_bench.tasks import PROTOCOL_VERSION, protocol_hash
from tests.repro.portable import train_portable

pytestmark = pytest.mark.repro

GOLDEN_DIR = Path(__file__).parent / "golden" / "state-sac-cartpole-swingup"
GOLDEN_PORTABLE_DIR = Path(__file__).parent / "golden" / "state-sac-cartpole-swingup-portable"
#: The golden run: 8000 env steps of state-sac on cartpole-swingup (2000 agent steps, 1000 of them
#: random collection, 2000 gradient steps at batch 64), 4 evaluations of 3 episodes.
GOLDEN = RunConfig(
    agent="state-sac",
    task="cartpole-swingup",
    seed=7,
    budget_env_steps=8000,
    device="cpu",
    agent_config={"batch_size": 64},
    eval_every_env_steps=2000,
    eval_episodes=3,
    eval_workers=0,
    torch_threads=1,
)
#: The golden run in portable numerics (made in a fresh process: tests/repro/portable.py).
GOLDEN_PORTABLE = dataclasses.replace(GOLDEN, numerics="portable")
#: The short pixel runs of the determinism check (about a minute each on 2 CPU cores).
PIXEL_RUNS = {
    "sac": RunConfig(
        agent="sac",
        task="cartpole-swingup",
        seed=3,
        budget_env_steps=1200,
        device="cpu",
        agent_config={"batch_size": 16},
        initial_collect_agent_steps=200,
        eval_every_env_steps=1000,
        eval_episodes=1,
        eval_workers=0,
        torch_threads=1,
    ),
}
PIXEL_RUNS["pisac"] = dataclasses.replace(PIXEL_RUNS["sac"], agent="pisac", pretrain_updates=5)
#: Whether this CPU has bf16 kernels; without them bf16 is emulated (a 20-minute test, not 2).
NATIVE_BF16 = bf16_emulation(torch.device("cpu")) is None
#: The fastest encoder options (compiled FRN kernels, bf16 where the CPU has it, channels_last) are
#: deterministic too.
PIXEL_RUNS["pisac-compiled"] = dataclasses.replace(
    PIXEL_RUNS["pisac"],
    agent_config={
        "batch_size": 16, "bf16": NATIVE_BF16, "channels_last": True, "compile_encoder": True,
    },
)  # fmt: skip
PIXEL_RUNS["state-sac"] = dataclasses.replace(GOLDEN, seed=11, budget_env_steps=6000)
#: The kind of CPU that made the golden and committed fast records: an Intel CPU (MKL takes its
#: Intel code paths only on Intel CPUs) with torch's AVX512 kernels (an Intel Xeon with AVX-512 and
#: AMX). Other CPUs round float32 differently: on an AVX2 AMD EPYC (2026-12-18) the committed
#: record's first evaluation, of the untrained actor, differed in the 7th digit (2.2329619509680683
#: against 2.232962498820885), and an AMD EPYC Zen 4, whose torch kernels are AVX512 too, gave the
#: AVX2 EPYC's 2.232962498820885 (2026-12-24). There the two comparisons are expected to fail.
RECORDS_CPU_VENDOR, RECORDS_CPU_CAPABILITY = "Intel", "AVX512"
HERE = compute_info("cpu")
on_the_records_cpu = pytest.mark.xfail(
    not (
        HERE["cpu"].startswith(RECORDS_CPU_VENDOR) and HERE["cpu_capability"] == RECORDS_CPU_CAPABILITY
    ),
    reason=f"the records were made on an {RECORDS_CPU_VENDOR} CPU with {RECORDS_CPU_CAPABILITY} "
    f"kernels; this one is {cpu_label(HERE)}, whose float32 rounding differs",
    strict=False,
)


def record_differences(expected_dir: Path, actual_dir: Path) -> list[str]:
    """What differs between two run records: evaluations, final-state digest, and the versions."""
    expected, actual = RunRecord(expected_dir), RunRecord(actual_dir)
    out = []
    exp_evals, act_evals = expected.evals(), actual.evals()
    if [e["env_steps"] for e in exp_evals] != [e["env_steps"] for e in act_evals]:
        out.append(
            f"evaluation points: expected {[e['env_steps'] for e in exp_evals]}, "
            f"got {[e['env_steps'] for e in act_evals]}"
        )
    for exp, act in zip(exp_evals, act_evals, strict=False):
        if exp["returns"] != act["returns"]:
            out.append(
                f"returns at {exp['env_steps']} env steps: expected {exp['returns']}, got {act['returns']}"
            )
    exp_digest = expected.summary().get("agent_state_sha256")
    act_digest = actual.summary().get("agent_state_sha256")
    if exp_digest != act_digest:
        out.append(f"final agent state sha256: expected {exp_digest}, got {act_digest}")
    exp_config, act_config = expected.config(), actual.config()
    if exp_config["identity"] != act_config["identity"]:
        keys = sorted(set(exp_config["identity"]) | set(act_config["identity"]))
        changed = {
            k: (exp_config["identity"].get(k), act_config["identity"].get(k))
            for k in keys
            if exp_config["identity"].get(k) != act_config["identity"].get(k)
        }
        out.append(f"run settings (expected, got): {changed}")
    if out:
        out.append(f"versions of the expected record: {exp_config['versions']}")
        out.append(f"versions of this run:            {act_config['versions']}")
    return out


def _run_twice(config: RunConfig, tmp_path: Path) -> tuple[Path, Path]:
    first, second = tmp_path / "first", tmp_path / "second"
    train(config, first, progress=False)
    train(config, second, progress=False)
    return first, second


@pytest.mark.parametrize("name", list(PIXEL_RUNS))
def test_same_seed_twice_gives_identical_records(name, tmp_path):
    first, second = _run_twice(PIXEL_RUNS[name], tmp_path)
    differences = record_differences(first, second)
    assert not differences, "\n".join(differences)
    assert RunRecord(first).summary()["agent_state_sha256"]
    assert RunRecord(first).metrics() == RunRecord(second).metrics()


@on_the_records_cpu
def test_golden_record_is_reproduced(tmp_path):
    assert (GOLDEN_DIR / "evals.json").exists(), f"no golden record in {GOLDEN_DIR}; regenerate it"
    train(GOLDEN, tmp_path / "run", progress=False)
    differences = record_differences(GOLDEN_DIR, tmp_path / "run")
    assert not differences, "the golden record was not reproduced:\n" + "\n".join(differences)


def test_golden_portable_record_is_reproduced_on_any_cpu(tmp_path):
    """No xfail: a record in portable numerics repeats on every x86-64 CPU with AVX2."""
    assert (GOLDEN_PORTABLE_DIR / "evals.json").exists(), f"no record in {GOLDEN_PORTABLE_DIR}"
    train_portable(GOLDEN_PORTABLE, tmp_path / "run")
    differences = record_differences(GOLDEN_PORTABLE_DIR, tmp_path / "run")
    recorded = RunRecord(GOLDEN_PORTABLE_DIR).config()["numerics"]
    assert not differences, (
        f"the portable golden record (made on {recorded['cpu']}, {recorded['cpu_flags']}) was not "
        "reproduced:\n" + "\n".join(differences)
    )


def test_a_changed_seed_or_hyperparameter_is_caught(tmp_path):
    """The comparison fails, with a readable diff, when the golden run's settings change."""
    for name, config in {
        "seed": dataclasses.replace(GOLDEN, seed=GOLDEN.seed + 1, budget_env_steps=6000),
        "batch_size": dataclasses.replace(
            GOLDEN, agent_config={"batch_size": 32}, budget_env_steps=6000
        ),
    }.items():
        train(config, tmp_path / name, progress=False)
        differences = record_differences(GOLDEN_DIR, tmp_path / name)
        text = "\n".join(differences)
        assert (
            "evaluation points: expected [0, 2000, 4000, 6000, 8000], got [0, 2000, 4000, 6000]" in text
        )
        # Training starts after the 1000-agent-step collection (4000 env steps).
        assert "returns at 6000 env steps: expected" in text
        assert f"'{name}'" in text or name in text  # the changed setting is named
        assert "versions of the expected record:" in text


#: A committed 100k record of the measured leaderboard, made under the lock's versions.
COMMITTED = Path(__file__).resolve().parents[2] / "results/state-sac/state-sac/cartpole-swingup/seed_3"


@on_the_records_cpu
def test_a_committed_100k_record_is_reproduced_on_its_first_8000_env_steps():
    """``pisac-bench verify`` on a leaderboard record: a simulator or torch release that moves the
    numbers fails here, naming the versions that differ from the record's."""
    from pisac_bench.harness.report.verify import format_verification, verify_run

    result = verify_run(COMMITTED, 8000)
    report = format_verification(result)
    assert result.compared == 9, report
    assert result.identical, (
        "the committed record was not reproduced (install requirements/cpu-lock.txt):\n" + report
    )


#: The committed records in portable numerics, and how far ``tox -e repro`` reruns each: past the
#: task's random collection into training (state SAC, one seed per task), and, for the pixel SAC
#: record, its collection's evaluations (rendering and the untrained encoder, 5 of its 7; its
#: training updates cost about 5 s each in portable mode: ``pisac-bench verify RUN --env-steps
#: 6000`` checks all of it).
PORTABLE_RESULTS = Path(__file__).resolve().parents[2] / "results"
PORTABLE_PREFIX_ENV_STEPS = {
    "state-sac-portable/state-sac/cartpole-swingup/seed_3": 8000,
    "state-sac-portable/state-sac/reacher-easy/seed_3": 8000,
    "state-sac-portable/state-sac/ball_in_cup-catch/seed_3": 8000,
    "state-sac-portable/state-sac/cheetah-run/seed_0": 45000,
    "state-sac-portable/state-sac/walker-walk/seed_0": 22500,
    "state-sac-portable/state-sac/finger-spin/seed_0": 11000,
    "pixels-cpu-portable/sac/cartpole-swingup/seed_0": 4000,
}


def _reached_env_steps(run: str) -> int:
    summary = PORTABLE_RESULTS / run / "summary.json"
    return int(json.loads(summary.read_text()).get("env_steps") or 0) if summary.exists() else 0


COMMITTED_PORTABLE = [
    run for run, steps in PORTABLE_PREFIX_ENV_STEPS.items() if _reached_env_steps(run) >= steps
]


@pytest.mark.parametrize("run", COMMITTED_PORTABLE)
def test_a_committed_portable_record_is_reproduced_on_any_cpu(run):
    """``pisac-bench verify`` as a user runs it (it restarts itself in the record's portable mode)."""
    record = PORTABLE_RESULTS / run
    env_steps = PORTABLE_PREFIX_ENV_STEPS[run]
    evaluations = (
        1
        + env_steps
        // json.loads((record / "config.json").read_text())["resolved"]["eval_every_env_steps"]
    )
    done = subprocess.run(
        [sys.executable, "-m", "pisac_bench", "verify", str(record), "--env-steps", str(env_steps)],
        env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")},
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert "numerics portable: restarting with" in done.stderr
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"identical: all {evaluations} evaluations equal bit for bit" in done.stdout


def test_protocol_hash_is_stable():
    assert PROTOCOL_VERSION == "1.0"
    assert protocol_hash() == "ede7c2a2d8c6c668"


def regenerate(which: str) -> None:
    """Rewrite a golden record from a fresh run (config, evals, summary): ``fast`` (:data:`GOLDEN`,
    in this process) or ``portable`` (:data:`GOLDEN_PORTABLE`, in a fresh process)."""
    import tempfile

    target = GOLDEN_DIR if which == "fast" else GOLDEN_PORTABLE_DIR
    with tempfile.TemporaryDirectory() as tmp:
        if which == "fast":
            train(GOLDEN, Path(tmp) / "run", progress=False)
        else:
            train_portable(GOLDEN_PORTABLE, Path(tmp) / "run")
        target.mkdir(parents=True, exist_ok=True)
        for name in ("config.json", "evals.json", "summary.json"):
            shutil.copy(Path(tmp) / "run" / name, target / name)
    summary = json.loads((target / "summary.json").read_text())
    print(f"golden record written to {target}: {summary['agent_state_sha256']}")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--regenerate" and sys.argv[2] in ("fast", "portable"):
        regenerate(sys.argv[2])
    else:
        sys.exit("usage: python -m tests.repro.test_repro --regenerate fast|portable")
