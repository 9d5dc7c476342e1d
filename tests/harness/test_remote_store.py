"""Run records in an object store, against a real S3 endpoint on loopback (moto's server, s3fs).

The storage contract (whole writes, create-only refusal, listing), a run trained into ``s3://``
(its record byte-identical to a local run's), the resume after the staging directory is lost (a
retry on another node), the commit fence against a zombie attempt, the fallback past a commit whose
objects fail their sha256, and the readers (report, leaderboard build) on a store's records.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

pytest.importorskip("s3fs")
pytest.importorskip("moto.server")

from pisac_bench.cli import main  # noqa: E402
from pisac_bench.harness.records.run_record import RunRecord  # noqa: E402
from pisac_bench.harness.records.store import RemoteStore  # noqa: E402
from pisac_bench.harness.run.remote_run import (  # noqa: E402
    RemoteSink,
    RunSuperseded,
    pull_record,
    staging_dir,
)
from pisac_bench.harness.run.train import train  # noqa: E402
from tests.fakes import make_fake_env, small_run_config  # noqa: E402
from tests.s3_endpoint import s3_endpoint as s3_endpoint_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BUCKET = "pisac-bench-test"


@pytest.fixture(scope="module")
def s3_endpoint():
    """The loopback S3 endpoint of tests/s3_endpoint.py, with the test bucket."""
    with s3_endpoint_env(BUCKET):
        yield f"s3://{BUCKET}"


@pytest.fixture
def staging(tmp_path, monkeypatch):
    """This test's node-local staging root (a function: another root is another node)."""

    def node(name: str) -> Path:
        path = tmp_path / f"staging-{name}"
        monkeypatch.setenv("PISAC_BENCH_STAGING", str(path))
        return path

    node("a")
    return node


def test_the_storage_contract(s3_endpoint, tmp_path):
    store = RemoteStore(f"{s3_endpoint}/contract")
    assert store.read_bytes("missing.json") is None
    store.write_bytes("a/b.json", b"1")
    store.write_bytes("a/b.json", b"2")  # a whole replacement
    assert store.read_bytes("a/b.json") == b"2"
    assert store.create_bytes("a/commit", b"first") is True
    assert store.create_bytes("a/commit", b"second") is False  # If-None-Match: the fence
    assert store.read_bytes("a/commit") == b"first"
    local = tmp_path / "f.bin"
    local.write_bytes(b"\0" * 1000)
    store.put_file(local, "c/f.bin")
    store.get_file("c/f.bin", tmp_path / "back" / "f.bin")
    assert (tmp_path / "back" / "f.bin").read_bytes() == local.read_bytes()
    assert store.list_files() == ["a/b.json", "a/commit", "c/f.bin"]
    store.delete("c")
    assert store.list_files("c") == []


def test_a_run_in_the_store_is_a_local_runs_record_and_survives_losing_its_staging(
    s3_endpoint, staging, tmp_path
):
    uri = f"{s3_endpoint}/runs/state-sac/cartpole-swingup/seed_3"
    first = small_run_config(budget_env_steps=2000)
    train(first, uri, progress=False, env_factory=make_fake_env)
    store = RemoteStore(uri)
    keys = store.list_files()
    assert {"config.json", "evals.json", "metrics.jsonl", "summary.json"} <= set(keys)
    assert "checkpoints/commit-000002.json" in keys  # at 1000 and 2000 env steps
    local = tmp_path / "local"
    train(first, local, progress=False, env_factory=make_fake_env)
    assert store.read_bytes("evals.json") == (local / "evals.json").read_bytes()
    assert store.read_bytes("metrics.jsonl") == (local / "metrics.jsonl").read_bytes()

    # Node A is gone with its staging; the extension (a retry) runs on node B from the commit.
    shutil.rmtree(staging_dir(uri))
    staging("b")
    extended = small_run_config(budget_env_steps=3000)
    summary = train(extended, uri, progress=False, env_factory=make_fake_env)
    train(extended, local, progress=False, env_factory=make_fake_env)
    assert summary["status"] == "finished" and summary["env_steps"] == 3000
    assert store.read_bytes("evals.json") == (local / "evals.json").read_bytes()
    attempts = [json.loads(store.read_bytes(k)) for k in store.list_files("attempts")]
    assert [a["ended"] for a in attempts] == ["finished", "finished"]
    assert [a["from_generation"] for a in attempts] == [0, 2]


def test_a_zombie_attempt_loses_the_commit_race_and_writes_nothing_more(s3_endpoint, tmp_path):
    store = RemoteStore(f"{s3_endpoint}/fence")
    checkpoint = tmp_path / "checkpoint"
    checkpoint.mkdir()
    for name in ("state.pt", "frames.npy", "manifest.json"):
        (checkpoint / name).write_bytes(name.encode())
    retry, zombie = RemoteSink(store, tmp_path, 4), RemoteSink(store, tmp_path, 4)
    retry.push_checkpoint(checkpoint)  # commits generation 5
    with pytest.raises(RunSuperseded, match="committed checkpoint generation 5 first"):
        zombie.push_checkpoint(checkpoint)
    (tmp_path / "evals.json").write_text("[]")
    zombie.pushed(tmp_path / "evals.json")
    assert store.read_bytes("evals.json") is None  # nothing more from the zombie
    commit = json.loads(store.read_bytes("checkpoints/commit-000005.json"))
    assert commit["attempt"]["pid"] == retry.attempt["pid"] and retry.generation == 5


def test_a_commit_whose_objects_fail_their_sha256_falls_back_to_the_one_before(
    s3_endpoint, staging, tmp_path, capsys
):
    uri = f"{s3_endpoint}/runs/fallback"
    train(small_run_config(budget_env_steps=2000), uri, progress=False, env_factory=make_fake_env)
    store = RemoteStore(uri)
    store.write_bytes("checkpoints/gen-000002/state.pt", b"a partial upload")
    generation = pull_record(store, tmp_path / "pulled", checkpoint=True)
    assert generation == 1 and "does not match its commit's sha256" in capsys.readouterr().err
    state = json.loads((tmp_path / "pulled" / "checkpoint" / "manifest.json").read_text())
    assert set(state) == {"state.pt", "frames.npy"}


def test_readers_take_a_stores_records(s3_endpoint, tmp_path, capsys):
    """The committed state-SAC records, uploaded: report and leaderboard build read them from the
    store, and the board built from there is the committed one, byte for byte."""
    store = RemoteStore(f"{s3_endpoint}/committed")
    records = ROOT / "results" / "state-sac"
    for path in sorted(records.rglob("*")):
        if path.is_file() and "checkpoint" not in path.parts:
            store.put_file(path, path.relative_to(records).as_posix())
    board = tmp_path / "measured.json"
    shutil.copy(ROOT / "leaderboards" / "measured.json", board)
    args = ["leaderboard", "build", f"{s3_endpoint}/committed", "-o", str(board), "--skip-refused"]
    assert main([*args, "--replace"]) == 0
    assert board.read_bytes() == (ROOT / "leaderboards" / "measured.json").read_bytes()
    capsys.readouterr()
    uri = f"{s3_endpoint}/committed/state-sac/cartpole-swingup"
    assert main(["report", uri, "--random-episodes", "0", "--out", f"{s3_endpoint}/report"]) == 0
    assert "state-sac" in capsys.readouterr().out
    assert "report.md" in RemoteStore(f"{s3_endpoint}/report").list_files()
    assert RunRecord(records / "state-sac" / "cartpole-swingup" / "seed_0").exists()
