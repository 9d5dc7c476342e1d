import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pisac_bench.agents.device import tune_cpu_allocator  # noqa: E402

# The harness does the same before training (see pisac_bench.agents.device.tune_cpu_allocator).
tune_cpu_allocator()
