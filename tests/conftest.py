import os

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True)
def _restore_torch_threads():
    """Give every test torch's thread count as it found it: a run with ``torch_threads`` sets it
    for the whole process, and float reductions (evaluation returns, last digits) depend on it, so
    a test comparing an in-process run with a subprocess one would see the earlier test's count."""
    threads = torch.get_num_threads()
    yield
    if torch.get_num_threads() != threads:
        torch.set_num_threads(threads)
