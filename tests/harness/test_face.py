"""``pisac_bench.harness``: a lazy face over its four wings."""

import importlib
import subprocess
import sys

import pytest

import pisac_bench.harness as harness


def test_importing_the_harness_loads_no_wing_and_no_torch():
    script = (
        "import sys, pisac_bench.harness as h\n"
        "loaded = sorted(m for m in sys.modules if m.startswith('pisac_bench.harness.'))\n"
        "assert loaded == [] and 'torch' not in sys.modules, (loaded, 'torch' in sys.modules)\n"
        "h.EvalSchedule(1000, 100_000, 4)\n"
        "assert 'torch' not in sys.modules\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("name", harness.__all__)
def test_each_name_of_the_face_is_its_wings_object(name):
    module = importlib.import_module(f"pisac_bench.harness.{harness._EXPORTS[name]}")
    assert getattr(harness, name) is getattr(module, name)
    assert name in dir(harness)


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="has no attribute 'trian'"):
        harness.trian  # noqa: B018
