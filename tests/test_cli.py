import subprocess
import sys

from pisac_bench.cli import main


def test_tasks_prints_the_table(capsys):
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    assert "| cheetah-run | 4 | 10000 | 10000 | 4 | 2500 | 0 | 460 ± 93 | 801 ± 23 |" in out
    assert "protocol 1.0" in out


def test_env_prints_the_observation(capsys):
    assert main(["env", "cartpole-swingup", "--agent-steps", "3"]) == 0
    out = capsys.readouterr().out
    assert "(9, 84, 84) uint8" in out and "3 random agent steps = 12 env steps" in out


def test_unknown_task_exits_nonzero():
    result = subprocess.run(
        [sys.executable, "-m", "pisac_bench.cli", "env", "cheetah-runn"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert "did you mean 'cheetah-run'" in result.stderr


def test_a_closed_pipe_ends_quietly():
    """``pisac-bench agents | head -1``: the reader has gone; no traceback, status 141."""
    import os
    import subprocess
    import sys

    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the first line is written
    script = "import sys; from pisac_bench.cli import main; sys.exit(main(['agents']))"
    done = subprocess.run(
        [sys.executable, "-c", script],
        stdout=write_end,
        stderr=subprocess.PIPE,
        timeout=120,
        check=False,
    )
    os.close(write_end)
    assert done.returncode == 141, done.stderr
    assert b"Traceback" not in done.stderr and b"BrokenPipe" not in done.stderr


def test_the_docstring_and_help_list_every_command_of_the_parser(capsys):
    """The module docstring's list is held to the parser's commands, in its order, and ``--help``
    (argparse's, from the parser) names each with its help line."""
    import re

    import pytest

    import pisac_bench.cli as cli

    names = cli.command_names()
    listed = re.findall(r"^    ([a-z-]+) {2,}\S", cli.__doc__, flags=re.MULTILINE)
    assert listed == names and len(names) == len(set(names)) >= 13
    with pytest.raises(SystemExit) as stopped:
        main(["--help"])
    help_text = capsys.readouterr().out
    assert stopped.value.code == 0 and "Exit status: 0 done" in help_text
    assert all(re.search(rf"^    {re.escape(name)}\b", help_text, re.MULTILINE) for name in names)
