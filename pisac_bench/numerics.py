"""Numerics modes: which CPU kernels a run's float arithmetic goes through, and what it records.

A seeded CPU run repeats bit for bit only where every library picks the same code path. By
default (``numerics="fast"``) each library picks the fastest one for the CPU at hand, so a record
made on an Intel Xeon with AVX-512 and AMX differs from its rerun on an AMD EPYC with AVX2 from the
first evaluation on (docs/reproducing.md, "Bit for bit on any x86-64 CPU").

``numerics="portable"`` pins every library's code path to one that runs the same instructions on
any x86-64 CPU with AVX2, Intel or AMD:

=============================  ===============  ===========================================
setting                        value            what it pins
=============================  ===============  ===========================================
``MKL_CBWR``                   ``COMPATIBLE``   MKL's reproducibility branch (BLAS: every
                                                linear layer and, here, every convolution):
                                                SSE2 without ``rcpps``/``rsqrtps``, the one
                                                branch MKL documents as the same on Intel
                                                and non-Intel CPUs (``AVX2`` is Intel-only)
``MKL_ENABLE_INSTRUCTIONS``    ``AVX2``         MKL's dispatch outside that branch: its vector
                                                math (torch's ``exp``, ``log``, ``tanh``,
                                                ``erf``, ``sin``, ``sqrt``) runs its AVX2 code
                                                on an Intel CPU with AVX-512 too
``ATEN_CPU_CAPABILITY``        ``avx2``         torch's own vector kernels (elementwise ops,
                                                reductions, Adam)
``ONEDNN_MAX_CPU_ISA``         ``AVX2``         oneDNN, where anything still reaches it
``NPY_DISABLE_CPU_FEATURES``   AVX-512 groups   numpy's AVX-512 loops (reward shaping, the
                                                wrappers' float64 math)
``GALLIUM_OVERRIDE_CPU_CAPS``  ``sse4.1``       the code llvmpipe generates for rendering
``LP_NATIVE_VECTOR_WIDTH``     ``128``          llvmpipe's vector width
in process                     off              ``torch.backends.mkldnn`` and ``nnpack``:
                                                convolutions go through ATen's im2col and
                                                MKL's GEMM instead of oneDNN's JIT kernels,
                                                whose blocking follows the CPU's caches
in process                     fused Adam       the reference agents' optimizers
                                                (:func:`pisac_bench.agents.optim.adam`)
=============================  ===============  ===========================================

One kernel is not pinned by any setting: ``torch.sqrt`` of a float tensor goes through MKL's
vector math (``vsSqrt``, high-accuracy mode), which is not correctly rounded and ignores
``MKL_CBWR``: on 50,000 uniform floats it differs from the correctly rounded square root at 9,874
elements on an AMD EPYC Zen 4 and at 10,292 on emulated Intel Haswell and AMD EPYC-Milan CPUs.
torch's default Adam takes its denominators' square roots that way; its fused CPU kernel takes
them from ATen's own vector code, which is exact, so portable mode builds fused Adams. An agent
of one's own that calls ``torch.sqrt`` (or ``Tensor.sqrt``) is not portable;
``x * torch.rsqrt(x)`` is.

The rest of MKL's vector math that torch reaches (``exp``, ``log``, ``tanh``, ``erf``, ``sin``
of float tensors: the policies' squashing and log-probabilities) is not correctly rounded either
(1.0 %, 8.2 %, 0.01 %, 1.4 % and 5.3 % of 1,000,000 uniform floats differ from the rounded
float64 result), but it gives the same bits on an AMD EPYC Zen 4 (whatever the cap) and in MKL's
SSE4.2 and AVX2 code on an emulated Intel Haswell. Its AVX-512 code, which it would pick on an
Intel Xeon, cannot be emulated here, so ``MKL_ENABLE_INSTRUCTIONS=AVX2`` keeps MKL off it.

The environment settings must be in force before torch (and MKL, numpy, Mesa) load: the
command line sets them and restarts itself once (:func:`restart_with_settings`), saying so on
stderr; a program that calls :func:`pisac_bench.harness.run.train.train` itself sets them before it
imports torch (``pisac-bench numerics`` prints them as shell exports: ``eval "$(pisac-bench numerics)"``), and a run
whose settings are not in force is refused (:func:`check_in_force`). Portable mode needs fp32 and
eager kernels: ``bf16=true`` (AMX and AVX512-BF16 round differently) and ``compile_encoder=true``
(``torch.compile`` builds with ``-march=native``) are refused, as is a CUDA device.

This module imports neither torch nor numpy at module level, so the command line can consult it
before anything heavy loads.
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import sys
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

__all__ = [
    "MODES",
    "NumericsError",
    "check_in_force",
    "check_run_numerics",
    "cpu_flags",
    "missing_settings",
    "numerics_differences",
    "numerics_record",
    "portable_conflicts",
    "portable_kernels_active",
    "restart_with_settings",
    "run_kernels",
    "settings_for",
    "shell_assignments",
]

#: The numerics modes of a run (``RunConfig.numerics``).
MODES = ("fast", "portable")

#: The environment of portable mode (see the module docstring for what each pins).
PORTABLE_SETTINGS: dict[str, str] = {
    "MKL_CBWR": "COMPATIBLE",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
    "ATEN_CPU_CAPABILITY": "avx2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "GALLIUM_OVERRIDE_CPU_CAPS": "sse4.1",
    "LP_NATIVE_VECTOR_WIDTH": "128",
}
#: Every variable that moves a run's numerics, recorded in ``config.json`` whatever the mode.
RECORDED_SETTINGS = (*PORTABLE_SETTINGS, "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: /proc/cpuinfo flags that decide which kernels the libraries pick.
RELEVANT_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_tile", "amx_bf16")
#: Set in the restarted process, so that a restart happens at most once.
_RESTARTED = "PISAC_BENCH_NUMERICS_RESTARTED"


class NumericsError(ValueError):
    """A run's numerics mode cannot be honoured here (the message says what to do)."""


def _check_mode(mode: str) -> str:
    if mode not in MODES:
        raise NumericsError(f"numerics must be one of {', '.join(MODES)}, got {mode!r}")
    return mode


def settings_for(mode: str) -> dict[str, str]:
    """The environment a mode needs before torch loads (none for ``fast``).

    >>> settings_for("fast")
    {}
    >>> settings_for("portable")["MKL_CBWR"]
    'COMPATIBLE'
    """
    return dict(PORTABLE_SETTINGS) if _check_mode(mode) == "portable" else {}


def missing_settings(mode: str, environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """The settings of ``mode`` that ``environ`` (default: this process's) lacks or has otherwise.

    >>> missing_settings("portable", {**PORTABLE_SETTINGS, "MKL_CBWR": "AVX2"})
    {'MKL_CBWR': 'COMPATIBLE'}
    """
    environ = os.environ if environ is None else environ
    return {k: v for k, v in settings_for(mode).items() if environ.get(k) != v}


def shell_assignments(mode: str) -> str:
    """The settings of ``mode`` as ``export NAME=value`` lines for a shell.

    >>> shell_assignments("portable").splitlines()[0]
    'export MKL_CBWR=COMPATIBLE'
    """
    return "\n".join(f"export {_assignment(k, v)}" for k, v in settings_for(mode).items())


def _assignment(name: str, value: str) -> str:
    """``NAME=value`` as a shell reads it (quoted where it has to be).

    >>> _assignment("NPY_DISABLE_CPU_FEATURES", "X86_V4 AVX512_ICL")
    "NPY_DISABLE_CPU_FEATURES='X86_V4 AVX512_ICL'"
    """
    return f"{name}={shlex.quote(value)}"


def portable_conflicts(agent_config: Mapping[str, Any], device: str | None) -> list[str]:
    """Why a run's settings cannot be portable (empty when they can).

    >>> portable_conflicts({"bf16": True, "channels_last": True}, "cpu")
    ['bf16=true (bf16 kernels differ between AMX, AVX512-BF16 and emulation): use fp32']
    """
    problems = []
    if agent_config.get("bf16"):
        problems.append(
            "bf16=true (bf16 kernels differ between AMX, AVX512-BF16 and emulation): use fp32"
        )
    if agent_config.get("compile_encoder"):
        problems.append(
            "compile_encoder=true (torch.compile builds its kernels for this CPU, -march=native): "
            "leave it off"
        )
    if device is not None and not str(device).startswith("cpu"):
        problems.append(f"device {device} (portable numerics pins CPU kernels only): use --device cpu")
    return problems


def restart_with_settings(mode: str, argv: Sequence[str]) -> None:
    """Restart this command with ``mode``'s settings in its environment, if any are missing.

    Returns when nothing is missing. Otherwise replaces the process (same pid, same arguments:
    ``python -m pisac_bench ARGV``) after one line on stderr naming the settings; a restarted
    process that still lacks them is refused, so this never loops.

    Raises:
        NumericsError: the settings are missing after a restart.
    """
    missing = missing_settings(mode)
    if not missing:
        return
    if os.environ.get(_RESTARTED):
        raise NumericsError(
            f"numerics {mode}: {sorted(missing)} are still not set after a restart; set them "
            f"yourself:\n{shell_assignments(mode)}"
        )
    print(
        f"pisac-bench: numerics {mode}: restarting with "
        + " ".join(_assignment(k, v) for k, v in missing.items()),
        file=sys.stderr,
        flush=True,
    )
    env = {**os.environ, **missing, _RESTARTED: "1"}
    os.execve(sys.executable, [sys.executable, "-m", "pisac_bench", *argv], env)


def check_in_force(mode: str) -> None:
    """Refuse a run of ``mode`` whose settings were not in force when torch loaded.

    For ``portable``: every variable of :data:`PORTABLE_SETTINGS` is set, and torch's kernels are
    its AVX2 ones (which they are only if ``ATEN_CPU_CAPABILITY`` was set before torch chose them,
    and the CPU has AVX2).

    Raises:
        NumericsError: naming what is missing and how to set it.
    """
    if _check_mode(mode) == "fast":
        return
    missing = missing_settings(mode)
    if missing:
        raise NumericsError(
            f"numerics portable needs {sorted(missing)} set before torch loads; run it through "
            "`pisac-bench train --numerics portable` (which sets them), or start Python with:\n"
            + shell_assignments(mode)
        )
    import torch

    capability = torch.backends.cpu.get_cpu_capability()
    if capability != "AVX2":
        have = set(cpu_flags())
        why = (
            "this CPU has no AVX2+FMA, which portable numerics needs"
            if not {"avx2", "fma"} <= have
            else "ATEN_CPU_CAPABILITY was set after torch chose its kernels: set it before Python starts"
        )
        raise NumericsError(f"numerics portable: torch runs its {capability} kernels here; {why}")


def check_run_numerics(mode: str, agent_config: Mapping[str, Any], device: str | None) -> None:
    """Refuse, before anything is built or written, a run whose numerics mode cannot hold.

    ``portable``: no :func:`portable_conflicts`, no CUDA device picked by default (give
    ``--device cpu`` on a GPU machine) and the settings in force (:func:`check_in_force`).

    Raises:
        NumericsError: naming each problem and what to do.
    """
    if _check_mode(mode) == "fast":
        return
    problems = portable_conflicts(agent_config, device)
    if device is None:
        import torch

        if torch.cuda.is_available():
            problems.append("no device given and CUDA is present: give --device cpu")
    if problems:
        raise NumericsError("numerics portable cannot hold for this run: " + "; ".join(problems))
    check_in_force(mode)


@contextlib.contextmanager
def run_kernels(mode: str) -> Iterator[None]:
    """The in-process part of a mode, for the length of a run (restored after it).

    ``portable`` turns torch's oneDNN and NNPACK paths off, so convolutions go through ATen's
    im2col and MKL's GEMM (pinned by ``MKL_CBWR``). ``fast`` changes nothing.
    """
    global _PORTABLE_KERNELS
    if _check_mode(mode) == "fast":
        yield
        return
    import torch

    saved = (torch.backends.mkldnn.enabled, torch._C._get_nnpack_enabled(), _PORTABLE_KERNELS)
    torch.backends.mkldnn.enabled = False  # type: ignore[assignment]
    torch._C._set_nnpack_enabled(False)
    _PORTABLE_KERNELS = True
    try:
        yield
    finally:
        torch.backends.mkldnn.enabled = saved[0]
        torch._C._set_nnpack_enabled(saved[1])
        _PORTABLE_KERNELS = saved[2]


#: Whether :func:`run_kernels` ``("portable")`` is in force (agents built in it use fused Adam).
_PORTABLE_KERNELS = False


def portable_kernels_active() -> bool:
    """Whether this is inside :func:`run_kernels` ``("portable")``.

    An agent built now should use :func:`pisac_bench.agents.optim.adam` (or ``fused=True``) and
    avoid ``torch.sqrt``.

    >>> portable_kernels_active()
    False
    """
    return _PORTABLE_KERNELS


def cpu_flags(cpuinfo: str | None = None) -> list[str]:
    """The :data:`RELEVANT_FLAGS` this CPU has (from ``/proc/cpuinfo``; empty where unreadable).

    >>> cpu_flags("flags : fpu sse2 avx2 fma avx512f")
    ['avx2', 'fma', 'avx512f']
    """
    if cpuinfo is None:
        try:
            with open("/proc/cpuinfo") as f:
                cpuinfo = f.read()
        except OSError:
            return []
    for line in cpuinfo.splitlines():
        if line.startswith("flags"):
            have = set(line.split(":", 1)[1].split())
            return [f for f in RELEVANT_FLAGS if f in have]
    return []


def _library_versions() -> dict[str, str | None]:
    """MKL's and oneDNN's versions as torch's build reports them."""
    import torch

    shown = torch.__config__.show()
    mkl = re.search(r"Math Kernel Library Version ([^\s]+)", shown)
    onednn = re.search(r"MKL-DNN v([0-9.]+)", shown) or re.search(r"oneDNN v([0-9.]+)", shown)
    return {"mkl": mkl.group(1) if mkl else None, "onednn": onednn.group(1) if onednn else None}


def numerics_record(mode: str) -> dict[str, Any]:
    """What ``config.json`` records of a run's numerics (``numerics``).

    ``mode``; the CPU (model name, :data:`RELEVANT_FLAGS`); the kernels in use (torch's
    capability, numpy's SIMD groups in use, whether oneDNN and NNPACK are on); MKL's and oneDNN's
    versions; and every variable of :data:`RECORDED_SETTINGS` (None where unset).
    """
    import numpy
    import torch

    from pisac_bench.doctor import cpu_name

    try:
        from numpy._core import _multiarray_umath as umath  # type: ignore[attr-defined]
    except ImportError:  # numpy 1.x
        from numpy.core import _multiarray_umath as umath  # type: ignore[no-redef]
    features = getattr(umath, "__cpu_features__", {})
    dispatch = list(getattr(umath, "__cpu_dispatch__", ()))
    return {
        "mode": mode,
        "cpu": cpu_name(),
        "cpu_flags": cpu_flags(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "numpy_simd": [name for name in dispatch if features.get(name)],
        "numpy": numpy.__version__,
        "mkldnn_enabled": bool(torch.backends.mkldnn.enabled),
        "nnpack_enabled": bool(torch._C._get_nnpack_enabled()),
        **_library_versions(),
        "settings": {k: os.environ.get(k) for k in RECORDED_SETTINGS},
    }


def numerics_differences(recorded: Mapping[str, Any], here: Mapping[str, Any]) -> list[str]:
    """Each way this machine's numerics differ from a record's, one line each.

    A record made before numerics were recorded (``{}``) says so once.

    >>> numerics_differences({"mode": "fast", "cpu_flags": ["avx2"]}, {"mode": "fast", "cpu_flags": ["avx2", "avx512f"]})
    ["cpu_flags: record ['avx2'], ['avx2', 'avx512f'] here"]
    >>> numerics_differences({}, {"mode": "fast"})
    ['numerics: not recorded (a record made before runs recorded them)']
    """
    if not recorded:
        return ["numerics: not recorded (a record made before runs recorded them)"]
    lines = []
    for key in sorted(set(recorded) | set(here)):
        if key == "settings":
            a, b = recorded.get(key) or {}, here.get(key) or {}
            for name in sorted(set(a) | set(b)):
                if a.get(name) != b.get(name):
                    lines.append(f"{name}: record {a.get(name)!r}, {b.get(name)!r} here")
        elif recorded.get(key) != here.get(key):
            lines.append(f"{key}: record {recorded.get(key)!r}, {here.get(key)!r} here")
    return lines
