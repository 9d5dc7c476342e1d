import os

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")


# The process's own count, before any test or fixture ran: a module-scoped fixture that trains with
# ``torch_threads`` would otherwise leave its count to every later test of the process.
PROCESS_TORCH_THREADS = torch.get_num_threads()


@pytest.fixture(autouse=True)
def _restore_torch_threads():
    """Start and end every test with the process's own torch thread count: float reductions
    (evaluation returns, last digits) depend on it, so a test comparing an in-process run with a
    subprocess one must run in-process with the count a fresh process gets."""
    torch.set_num_threads(PROCESS_TORCH_THREADS)
    yield
    torch.set_num_threads(PROCESS_TORCH_THREADS)
