"""Device choice and mixed precision, shared by the reference agents."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import sys
from collections.abc import Iterator

import torch

__all__ = [
    "autocast",
    "bf16_emulation",
    "resolve_device",
    "torch_threads",
    "torch_threads_while",
    "tune_cpu_allocator",
]


def resolve_device(device: str | torch.device | None = None) -> torch.device:
    """``None`` or ``"auto"``: CUDA when present, else CPU; otherwise the device named.

    Raises:
        ValueError: not a torch device name, a device other than CPU, CUDA or MPS, or one this
            machine does not have.
    """
    if device is None or device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        resolved = torch.device(device)
    except (RuntimeError, TypeError) as error:
        raise ValueError(
            f"device {device!r} is not a torch device ({error}); use cpu, cuda or cuda:N"
        ) from None
    if resolved.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device {device!r} was requested but CUDA is not available; use 'cpu'")
        count = torch.cuda.device_count()
        if resolved.index is not None and resolved.index >= count:
            raise ValueError(
                f"device {device!r} does not exist: this machine has {count} CUDA device(s), "
                f"cuda:0 to cuda:{count - 1}"
            )
    elif resolved.type == "mps":
        if not torch.backends.mps.is_available():
            raise ValueError(f"device {device!r} was requested but MPS is not available; use 'cpu'")
    elif resolved.type != "cpu":
        raise ValueError(
            f"device {device!r} is not one the agents run on; use cpu, cuda, cuda:N (or mps)"
        )
    return resolved


def torch_threads(threads: int | None = None) -> int:
    """The intra-op thread count of torch, after setting it to ``threads`` when given."""
    if threads is not None:
        torch.set_num_threads(int(threads))
    return torch.get_num_threads()


@contextlib.contextmanager
def torch_threads_while(threads: int) -> Iterator[int]:
    """Inside: torch's intra-op thread count set to ``threads``; after: what it was.

    >>> before = torch.get_num_threads()
    >>> with torch_threads_while(1):
    ...     torch.get_num_threads()
    1
    >>> torch.get_num_threads() == before
    True
    """
    before = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        yield int(threads)
    finally:
        torch.set_num_threads(before)


def autocast(device: torch.device, bf16: bool) -> contextlib.AbstractContextManager:
    """bf16 autocast on ``device`` when ``bf16`` (AMX on CPUs that have it, tensor cores on GPUs)."""
    if not bf16:
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def bf16_emulation(device: torch.device) -> str | None:
    """Why bf16 autocast on ``device`` would run without bf16 hardware, or None where it has it.

    CPU: oneDNN's bf16 convolutions need AVX-512 (BW, VL, DQ), AVX-NE-CONVERT or AMX on x86, or the
    BF16 extension on Arm. Without them (AVX2 CPUs such as AMD's Zen 3) torch still runs bf16, much
    more slowly than float32: benchmarks/README.md measured a ``sac`` update 13x slower in the
    bf16 setting than in float32 with ``compile_encoder=true`` on such a CPU. CUDA: bf16 tensor
    cores need compute capability 8.0 (Ampere) or newer; ROCm and MPS are not judged here.
    """
    if device.type == "cpu":
        try:
            native = bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
        except (AttributeError, RuntimeError):  # a torch without oneDNN's query
            native = torch.backends.cpu.get_cpu_capability() == "AVX512"
        if native:
            return None
        return (
            f"this CPU ({torch.backends.cpu.get_cpu_capability()}) has no bf16 kernels (no AVX-512, "
            "AVX-NE-CONVERT or AMX), so bf16 runs emulated and far slower than float32; drop "
            "bf16=true and keep compile_encoder=true (see benchmarks/README.md)"
        )
    if device.type == "cuda" and torch.version.hip is None:
        major, minor = torch.cuda.get_device_capability(device)
        if major >= 8:
            return None
        return (
            f"{torch.cuda.get_device_name(device)} (compute capability {major}.{minor}) has no bf16 "
            "tensor cores (they need 8.0, Ampere, or newer), so bf16 runs emulated; drop bf16=true"
        )
    return None


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def tune_cpu_allocator(threshold_bytes: int = 1 << 30) -> bool:
    """Keep glibc from returning large freed blocks to the OS (Linux only; process-wide).

    Activations of the conv encoder at batch 256 are tens of MB each; by default glibc serves them
    with fresh ``mmap`` pages that the kernel zero-fills on every update. Raising the mmap and trim
    thresholds lets freed blocks be reused (during development it more than halved an encoder
    forward at batch 256 on this project's 2-core CPU machine). The same effect can
    be had without code by exporting ``MALLOC_MMAP_THRESHOLD_`` and ``MALLOC_TRIM_THRESHOLD_``
    before starting Python. Returns whether the settings were applied.
    """
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok_mmap = mallopt(_M_MMAP_THRESHOLD, threshold_bytes)
    ok_trim = mallopt(_M_TRIM_THRESHOLD, threshold_bytes)
    return bool(ok_mmap and ok_trim)
