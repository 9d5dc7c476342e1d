"""A sweep on a real multi-node Ray cluster survives losing the node its run trains on.

Three ``ray start`` processes on loopback, each in its own working directory with its own staging
directory (nothing shared but the network): a head with no CPUs (so no run lands there), node B,
and node A, which joins once the run trains on B. The run's record lives on an S3 endpoint on
loopback (moto's server). After the run's first checkpoint commit, node B's processes are killed
(its process group, by pid); Ray retries the task on node A, which resumes from the newest verified
commit. Judged against a reference run of the same config on a local disk: the same evaluations,
byte for byte. Slow (about two minutes): the cluster's start and Ray's node-death detection.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("s3fs")
pytest.importorskip("moto.server")

from pisac_bench.harness.records.store import RemoteStore  # noqa: E402
from pisac_bench.harness.run.sweep import run_sweep  # noqa: E402
from pisac_bench.harness.run.train import train  # noqa: E402
from tests.fakes import make_fake_env, small_run_config  # noqa: E402
from tests.s3_endpoint import s3_endpoint  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CONFIG = small_run_config(budget_env_steps=12_000, checkpoint_every_env_steps=1000, torch_threads=1)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray_start(
    args: list[str], cwd: Path, env: dict[str, str], private_tmpfs: Path | None = None
) -> subprocess.Popen:
    """``ray start --block ARGS`` in ``cwd``; with ``private_tmpfs``, in a mount namespace of its
    own where an empty tmpfs covers that directory (a node that does not share it)."""
    cwd.mkdir(parents=True, exist_ok=True)
    command = [str(Path(sys.executable).with_name("ray")), "start", "--block", *args]
    if private_tmpfs is not None:
        script = f'mount -t tmpfs tmpfs "{private_tmpfs}" && exec "$@"'
        command = ["unshare", "-m", "--propagation", "private", "sh", "-c", script, "sh", *command]
    log = (cwd / "ray-start.log").open("w")
    return subprocess.Popen(command, cwd=cwd, env=env, stdout=log, stderr=log, start_new_session=True)


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # ray start, its raylet and the node's workers
    except ProcessLookupError:
        pass
    proc.wait()


def _wait_for_nodes(address: str, count: int) -> None:
    """Until the cluster has ``count`` alive nodes (a driver connected only to count them)."""
    ray.init(address=address, log_to_driver=False)
    try:
        deadline = time.monotonic() + 120
        while sum(n["Alive"] for n in ray.nodes()) < count:
            assert time.monotonic() < deadline, "the nodes did not join"
            time.sleep(0.5)
    finally:
        ray.shutdown()


def _wait_for(predicate, timeout_s: float, what: str, alive: threading.Thread) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline or not alive.is_alive():
            raise AssertionError(
                f"{what}: did not happen (the sweep {'runs' if alive.is_alive() else 'ended'})"
            )
        time.sleep(0.2)


@pytest.mark.slow
def test_a_run_survives_losing_its_node_and_ends_as_an_uninterrupted_run(tmp_path):
    with s3_endpoint("cluster") as aws:
        _lose_a_node(tmp_path, aws)


def _lose_a_node(tmp_path: Path, aws: dict[str, str]) -> None:
    # ray.init(address=...) leaves RAY_ADDRESS in this process's environment: restored after.
    saved = {k: os.environ.get(k) for k in ("RAY_AUTH_TOKEN_PATH", "RAY_ADDRESS")}
    procs: list[subprocess.Popen] = []
    cleanup: list[str] = []
    try:
        uri = "s3://cluster/runs/state-sac/cartpole-swingup/seed_3"
        # Ray's token authentication, as on a real cluster: the machine's one token (made if
        # missing, as a bare ray.init() makes it), read by every node and by this driver; a driver
        # process keeps the token it first read, so a second token would fail here.
        ray_bin = str(Path(sys.executable).with_name("ray"))
        env_now = {k: v for k, v in os.environ.items() if k != "RAY_AUTH_TOKEN_PATH"}
        subprocess.run(
            [ray_bin, "get-auth-token", "--generate"], env=env_now, capture_output=True, check=True
        )
        base_env = {**os.environ, **aws, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
        base_env.pop("RAY_ADDRESS", None)
        port = _free_port()
        common = ["--num-cpus", "{cpus}", "--object-store-memory", "80000000", "--disable-usage-stats"]

        local_root = tmp_path / "local-root"  # node B sees an empty tmpfs there
        local_root.mkdir()
        private = os.geteuid() == 0 and shutil.which("unshare") is not None

        def node(name: str, cpus: int, *extra: str, tmpfs: Path | None = None) -> subprocess.Popen:
            env = {**base_env, "PISAC_BENCH_STAGING": str(tmp_path / name / "staging")}
            args = [a.format(cpus=cpus) for a in common] + list(extra)
            proc = _ray_start(args, tmp_path / name, env, tmpfs)
            procs.append(proc)
            return proc

        # A short --temp-dir: Ray's socket paths must stay under 108 bytes.
        ray_tmp = tempfile.mkdtemp(prefix="ray-", dir="/tmp")
        cleanup.append(ray_tmp)
        head = node("head", 0, "--head", "--port", str(port), "--include-dashboard", "false",
                    "--temp-dir", ray_tmp)  # fmt: skip
        address = f"127.0.0.1:{port}"
        time.sleep(5)
        assert head.poll() is None, (tmp_path / "head" / "ray-start.log").read_text()[-2000:]
        node_b = node("b", 1, "--address", address, tmpfs=local_root if private else None)
        if private:  # a local root that node B does not share is refused before anything trains
            local_run = str(local_root / "state-sac" / "cartpole-swingup" / "seed_3")
            _wait_for_nodes(address, 2)
            with pytest.raises(ValueError, match="is not shared by the Ray cluster's 2 nodes"):
                run_sweep([(CONFIG, local_run)], backend="ray", address=address, progress="off",
                          env_factory=make_fake_env)  # fmt: skip
            assert not any(local_root.iterdir())

        results: list = []
        sweep = threading.Thread(
            target=lambda: results.extend(
                run_sweep(
                    [(CONFIG, uri)],
                    backend="ray",
                    address=address,
                    progress="off",
                    env_factory=make_fake_env,
                    max_retries=2,
                )  # fmt: skip
            )
        )
        sweep.start()
        store = RemoteStore(uri)
        _wait_for(lambda: store.read_bytes("config.json") is not None, 180, "the run starts on B", sweep)
        node("a", 1, "--address", address)
        _wait_for(
            lambda: store.read_bytes("checkpoints/commit-000001.json") is not None,
            120,
            "the first commit",
            sweep,
        )
        killed_at = time.monotonic()
        _kill_group(node_b)
        sweep.join(timeout=400)
        assert not sweep.is_alive(), "the sweep did not end"
        (result,) = results
        assert result.outcome == "finished", result.detail
        attempts = [json.loads(store.read_bytes(k)) for k in store.list_files("attempts")]
        assert len(attempts) == 2
        first, second = sorted(attempts, key=lambda a: a["started_unix_s"])
        assert first["ended"] is None  # killed with its node
        assert second["ended"] == "finished" and second["from_generation"] >= 1
        resumed_after_s = second["started_unix_s"] - (time.time() - (time.monotonic() - killed_at))
        print(f"\nkill -> resume on node A: {resumed_after_s:.1f} s")

        reference = tmp_path / "reference"
        train(CONFIG, reference, progress=False, env_factory=make_fake_env)
        assert store.read_bytes("evals.json") == (reference / "evals.json").read_bytes()
        assert store.read_bytes("metrics.jsonl") == (reference / "metrics.jsonl").read_bytes()
    finally:
        for proc in reversed(procs):
            _kill_group(proc)
        for path in cleanup:
            shutil.rmtree(path, ignore_errors=True)
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
