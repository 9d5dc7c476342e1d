"""pisac-bench: benchmark pixel-based control agents on the DeepMind Control Suite against PI-SAC.

``import pisac_bench`` registers the Gymnasium ids of the benchmark tasks and imports nothing heavy;
:mod:`pisac_bench.wrappers` (dm_control) and :mod:`pisac_bench.agents` (torch) load on first use.
"""

from pisac_bench.tasks import PROTOCOL_VERSION, TASKS, get_task, protocol_hash
from pisac_bench.wrappers.registration import register_envs

__version__ = "0.2.0"

register_envs()

__all__ = ["PROTOCOL_VERSION", "TASKS", "__version__", "get_task", "protocol_hash"]
