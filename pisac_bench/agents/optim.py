"""The reference agents' optimizer: torch's Adam, fused in portable numerics.

In portable numerics (:mod:`pisac_bench.numerics`) the optimizers are ``fused=True``: torch's
default (single-tensor) Adam takes its denominators' square roots with ``Tensor.sqrt``, which
goes through MKL's vector math and rounds differently on different CPUs; the fused CPU kernel
takes them from ATen's own vector code, which is exact. In fast numerics nothing changes (the
records made before portable mode repeat as they were).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch

from pisac_bench.numerics import portable_kernels_active

__all__ = ["adam"]


def adam(params: Iterable[Any], lr: float) -> torch.optim.Adam:
    """``torch.optim.Adam(params, lr=lr)``, fused where portable kernels are in force."""
    return torch.optim.Adam(params, lr=lr, fused=True if portable_kernels_active() else None)
