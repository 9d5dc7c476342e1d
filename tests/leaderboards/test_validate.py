"""Malformed leaderboard files: each gives its JSON path and reason, exit 2, and nothing written."""

import copy
import json

import pytest

from pisac_bench.cli import main
from pisac_bench.leaderboards.build import empty_leaderboard
from pisac_bench.leaderboards.validate import MAX_FILE_BYTES, validate_data
from pisac_bench.tasks import protocol_hash

SHA = "0" * 64


def measured(seeds=(0, 1, 2), scores=(800.0, 820.0, 840.0), task="cartpole-swingup", budget=100_000):
    mean = sum(scores) / len(scores)
    std = (sum((s - mean) ** 2 for s in scores) / (len(scores) - 1)) ** 0.5 if len(scores) > 1 else None
    return {
        "agent": {"name": "state-sac", "version": "0.1.0", "source": "pisac_bench.agents.sac:StateSAC"},
        "task": task,
        "budget_env_steps": budget,
        "scores": [{"seed": s, "score": v} for s, v in zip(seeds, scores, strict=True)],
        "mean": mean,
        "std": std,
        "n_seeds": len(scores),
        "provenance": {
            "kind": "measured",
            "protocol_hash": protocol_hash(),
            "runs": [
                {"run_id": f"state-sac/{task}/seed_{s}", "seed": s, "config_sha256": SHA} for s in seeds
            ],
        },
        "evaluation": {"episodes": 10, "deterministic": True, "action_repeat": 4},
    }


def reported(agent="PI-SAC", task="cheetah-run", mean=460, std=93):
    return {
        "agent": {"name": agent, "version": "", "source": ""},
        "task": task,
        "budget_env_steps": 100_000,
        "scores": None,
        "mean": mean,
        "std": std,
        "n_seeds": 10,
        "provenance": {
            "kind": "reported",
            "source": "pisac-paper",
            "citation": "Lee et al. 2020",
            "table": "Table 1",
        },
        "evaluation": {"episodes": None, "deterministic": None},
    }


def valid():
    data = empty_leaderboard("test")
    data["sources"] = {"pisac-paper": "Lee et al., NeurIPS 2020"}
    data["entries"] = [measured(), reported()]
    return data


def test_the_valid_file_is_valid():
    assert validate_data(valid()) == []


def _edit(fn):
    def make():
        data = valid()
        fn(data)
        return json.dumps(data)

    return make


def _set(path, value):
    def fn(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return _edit(fn)


def _delete(path):
    def fn(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]

    return _edit(fn)


def _other_protocol(data):
    data["entries"][0]["provenance"]["protocol_hash"] = "0123456789abcdef"


def _duplicate(data):
    data["entries"].append(copy.deepcopy(data["entries"][0]))


def _seed_repeat(data):
    data["entries"][0] = measured(seeds=(0, 0, 2))


def _runs_not_seeds(data):
    data["entries"][0]["provenance"]["runs"][2]["seed"] = 7


#: (name, file text maker, JSON path expected in the error, reason fragment)
CASES = [
    ("truncated JSON", lambda: json.dumps(valid())[:-40], "$", "truncated"),
    ("not JSON at all", lambda: "entries: []", "$", "not valid JSON"),
    ("NaN in a score", lambda: json.dumps(valid()).replace("800.0", "NaN"), "$", "NaN"),
    ("top level is a list", lambda: "[]", "$", "is not of type 'object'"),
    ("schema version", _set(["schema_version"], "0.9"), "$.schema_version", "'1.0' was expected"),
    ("missing protocol", _delete(["protocol"]), "$", "'protocol' is a required property"),
    ("protocol hash format", _set(["protocol", "hash"], "xyz"), "$.protocol.hash", "does not match"),
    ("entries not a list", _set(["entries"], {}), "$.entries", "is not of type 'array'"),
    (
        "mean is a string",
        _set(["entries", 0, "mean"], "820"),
        "$.entries[0].mean",
        "is not of type 'number'",
    ),
    ("missing task", _delete(["entries", 0, "task"]), "$.entries[0]", "'task' is a required property"),
    (
        "budget is a float",
        _set(["entries", 0, "budget_env_steps"], 100000.5),
        "$.entries[0].budget_env_steps",
        "is not of type 'integer'",
    ),
    ("unknown field", _set(["entries", 0, "colour"], "red"), "$.entries[0]", "Additional properties"),
    (
        "score is null",
        _set(["entries", 0, "scores", 1, "score"], None),
        "$.entries[0].scores[1].score",
        "is not of type 'number'",
    ),
    ("negative std", _set(["entries", 1, "std"], -3), "$.entries[1].std", "less than the minimum"),
    (
        "unknown provenance kind",
        _set(["entries", 1, "provenance", "kind"], "rumoured"),
        "$.entries[1].provenance.kind",
        "is not one of ['imported', 'measured', 'reported']",
    ),
    (
        "reported without citation",
        _delete(["entries", 1, "provenance", "citation"]),
        "$.entries[1].provenance",
        "'citation' is a required property",
    ),
    (
        "bad config hash",
        _set(["entries", 0, "provenance", "runs", 0, "config_sha256"], "abc"),
        "$.entries[0].provenance.runs[0].config_sha256",
        "does not match",
    ),
    (
        "mean disagrees with the seeds",
        _set(["entries", 0, "mean"], 830.0),
        "$.entries[0].mean",
        "per-seed scores' mean is 820.0",
    ),
    (
        "std disagrees with the seeds",
        _set(["entries", 0, "std"], 5.0),
        "$.entries[0].std",
        "sample std (ddof=1) is 20.0",
    ),
    (
        "n_seeds disagrees",
        _set(["entries", 0, "n_seeds"], 5),
        "$.entries[0].n_seeds",
        "is 5 but there are 3",
    ),
    (
        "unknown task",
        _set(["entries", 1, "task"], "cheetah-walk"),
        "$.entries[1].task",
        "did you mean 'cheetah-run'",
    ),
    (
        "budget not a milestone",
        _set(["entries", 0, "budget_env_steps"], 200_000),
        "$.entries[0].budget_env_steps",
        "is not a milestone",
    ),
    (
        "mixed protocols",
        _edit(_other_protocol),
        "$.entries[0].provenance.protocol_hash",
        "cannot be mixed",
    ),
    ("duplicate entry", _edit(_duplicate), "$.entries[2]", "duplicate of $.entries[0]"),
    ("repeated seeds", _edit(_seed_repeat), "$.entries[0].scores", "seeds repeat"),
    (
        "runs are not the seeds",
        _edit(_runs_not_seeds),
        "$.entries[0].provenance.runs",
        "not the per-seed scores' seeds",
    ),
    (
        "measured without seeds",
        _set(["entries", 0, "scores"], None),
        "$.entries[0].scores",
        "need their per-seed scores",
    ),
    (
        "measured off-protocol evaluation",
        _set(["entries", 0, "evaluation", "episodes"], 5),
        "$.entries[0].evaluation",
        "10 deterministic episodes",
    ),
    (
        "unknown source",
        _set(["entries", 1, "provenance", "source"], "blog"),
        "$.entries[1].provenance.source",
        "is not a key of $.sources",
    ),
    (
        "one seed with a std",
        _set(["entries", 0], measured(seeds=(0,), scores=(800.0,)) | {"std": 0.0}),
        "$.entries[0].std",
        "must be null with one seed",
    ),
]


@pytest.mark.parametrize(("name", "make", "path", "reason"), CASES, ids=[c[0] for c in CASES])
def test_malformed_file(tmp_path, capsys, name, make, path, reason):
    target = tmp_path / "board.json"
    target.write_text(make())
    before = target.read_bytes()
    assert main(["leaderboard", "validate", str(target)]) == 2
    out = capsys.readouterr().err
    # The precise line: path and reason together.
    assert any(line.strip().startswith(f"{path}: ") and reason in line for line in out.splitlines()), out
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["board.json"]


def test_at_least_twenty_cases():
    assert len(CASES) >= 20


def test_huge_file_is_refused_before_parsing(tmp_path, capsys):
    target = tmp_path / "huge.json"
    with target.open("wb") as handle:
        handle.truncate(MAX_FILE_BYTES + 1)
    assert main(["leaderboard", "validate", str(target)]) == 2
    assert f"$: file is {MAX_FILE_BYTES + 1} bytes" in capsys.readouterr().err


def test_unreadable_inputs(tmp_path, capsys):
    (tmp_path / "binary.json").write_bytes(b"\xff\xfe{}")
    assert main(["leaderboard", "validate", str(tmp_path / "binary.json")]) == 2
    assert "$: not UTF-8 text" in capsys.readouterr().err
    assert main(["leaderboard", "validate", str(tmp_path)]) == 2  # a directory
    assert "$: cannot read the file" in capsys.readouterr().err
    assert main(["leaderboard", "validate", str(tmp_path / "missing.json")]) == 2
    assert "$: cannot read the file" in capsys.readouterr().err


def test_render_and_compare_refuse_a_bad_file(tmp_path, capsys):
    target = tmp_path / "board.json"
    target.write_text(json.dumps(valid())[:-10])
    out_md = tmp_path / "out.md"
    assert main(["leaderboard", "render", str(target), "-o", str(out_md)]) == 2
    assert main(["leaderboard", "compare", str(target), "--agent", "state-sac"]) == 2
    assert not out_md.exists()
    assert "truncated" in capsys.readouterr().err
