"""What in an update would stall or break on a GPU, found on any device, the CPU included.

On a CPU every tensor is on the host, so three mistakes that matter on a GPU go unseen there:

- **host reads**: ``.item()``, ``float(t)``, ``bool(t)`` (an ``if`` or ``assert`` on a tensor),
  ``.tolist()``, ``.numpy()``, ``.cpu()``: each waits for the GPU to finish all its queued work;
- **data-dependent shapes**: ``nonzero``, ``masked_select``, ``unique``, ``argwhere``,
  ``bincount``, ``repeat_interleave`` by a tensor, ``torch.where(cond)`` with one argument, indexing
  with a boolean mask: the output's size is known only once the GPU has computed it, so they
  synchronise too;
- **tensors made on the default device**: a factory (``torch.zeros``, ``arange``, ``tensor``,
  ``randn``, ...) called without ``device=``, which on a GPU run makes a CPU tensor that either fails
  beside the agent's tensors or costs a copy.

:func:`audit_device_use` runs a function under two modes and lists those calls when code outside
torch makes them directly (the agent's own lines; torch's internals, such as Adam's step counters,
which it keeps on the CPU on purpose, are not the agent's): a
:class:`~torch.overrides.TorchFunctionMode` sees the Python calls of the forward pass and the rest
of the update, and a :class:`~torch.utils._python_dispatch.TorchDispatchMode` sees the aten ops,
also those of a custom ``autograd.Function``'s backward, which the first does not reach. Each
finding names the file and line that made it. On a machine with CUDA the audit also turns on CUDA's
own synchronisation check (``torch.cuda.set_sync_debug_mode("warn")``) and records each warning it
gives as a host read at the line that caused it, torch's internals included: on a GPU the audit
sees the synchronisations themselves, not only the calls known to cause them.

Example:
    >>> import torch
    >>> def update():
    ...     loss = torch.ones(3, device="cpu").sum()
    ...     return loss.item()
    >>> [str(f).split(": ", 1)[1] for f in audit_device_use(update).findings]
    ['host read: .item()']
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from torch.overrides import TorchFunctionMode
from torch.utils._python_dispatch import TorchDispatchMode

__all__ = ["DeviceAudit", "DeviceFinding", "audit_device_use"]

_TORCH_DIR = os.path.dirname(torch.__file__) + os.sep
_THIS_FILE = os.path.abspath(__file__)

HOST_READ = "host read"
DATA_DEPENDENT = "data-dependent shape"
DEFAULT_DEVICE = "default device"

_HOST_READS = {
    torch.Tensor.item: ".item()",
    torch.Tensor.tolist: ".tolist()",
    torch.Tensor.numpy: ".numpy()",
    torch.Tensor.cpu: ".cpu()",
    torch.Tensor.__bool__: "bool(tensor): an if or assert on a tensor",
    torch.Tensor.__float__: "float(tensor)",
    torch.Tensor.__int__: "int(tensor)",
    torch.Tensor.__index__: "a tensor used as a Python index",
}
_DATA_DEPENDENT = {
    fn: fn.__name__
    for fn in (
        torch.nonzero,
        torch.Tensor.nonzero,
        torch.argwhere,
        torch.Tensor.argwhere,
        torch.masked_select,
        torch.Tensor.masked_select,
        torch.unique,
        torch.Tensor.unique,
        torch.unique_consecutive,
        torch.Tensor.unique_consecutive,
        torch.bincount,
        torch.Tensor.bincount,
    )
}
_FACTORIES = {
    getattr(torch, name): name
    for name in (
        "zeros",
        "ones",
        "empty",
        "full",
        "arange",
        "linspace",
        "logspace",
        "eye",
        "rand",
        "randn",
        "randint",
        "randperm",
        "empty_strided",
        "scalar_tensor",
        "tensor",
        "as_tensor",
    )
}
_INDEXING = (torch.Tensor.__getitem__, torch.Tensor.__setitem__)

_aten = torch.ops.aten
#: aten ops that synchronise with the device, by overload packet (the backward's view of them).
_SYNC_OPS = {
    _aten._local_scalar_dense: (HOST_READ, "a tensor's value read on the host"),
    _aten.nonzero: (DATA_DEPENDENT, "nonzero"),
    _aten.masked_select: (DATA_DEPENDENT, "masked_select"),
    _aten._unique2: (DATA_DEPENDENT, "unique"),
    _aten.unique_dim: (DATA_DEPENDENT, "unique"),
    _aten.unique_consecutive: (DATA_DEPENDENT, "unique_consecutive"),
    _aten.bincount: (DATA_DEPENDENT, "bincount"),
}
_INDEX_OPS = {_aten.index, _aten.index_put, _aten.index_put_}


@dataclass(frozen=True)
class DeviceFinding:
    """One call that a GPU run would pay for: its kind, what it was, and where it was made."""

    kind: str  # HOST_READ, DATA_DEPENDENT or DEFAULT_DEVICE
    what: str
    where: str  # "path:line"

    def __str__(self) -> str:
        return f"{self.where}: {self.kind}: {self.what}"


@dataclass
class DeviceAudit:
    """Findings, one per kind and place, in the order first met; ``with audit:`` records them.

    Example:
        >>> import torch
        >>> audit = DeviceAudit()
        >>> with audit:
        ...     mask = torch.ones(3, device="cpu") > 0
        >>> audit.findings
        []
    """

    findings: list[DeviceFinding] = field(default_factory=list)
    _modes: list[Any] = field(default_factory=list, repr=False, compare=False)

    def add(self, kind: str, what: str, where: str) -> None:
        """Record a finding, unless one of the same kind at the same place is recorded."""
        if all((f.kind, f.where) != (kind, where) for f in self.findings):
            self.findings.append(DeviceFinding(kind, what, where))

    def _record(self, found: tuple[str, str] | None, frame: Any) -> None:
        """A mode handler's classification ``(kind, what)``, at the audited code above ``frame``."""
        if found is not None:
            where = _audited_caller(frame)
            if where is not None:
                self.add(*found, where)

    def __enter__(self) -> DeviceAudit:
        if self._modes:
            raise RuntimeError("this DeviceAudit is already recording")
        self._modes = [_CallMode(self), _OpMode(self)]
        if torch.cuda.is_available():
            self._modes.append(_CudaSyncWarnings(self))
        for mode in self._modes:
            mode.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        modes, self._modes = self._modes, []
        for mode in reversed(modes):
            mode.__exit__(*exc)


class _CudaSyncWarnings:
    """CUDA's synchronisation warnings on while recording, each one added as a host read."""

    MARK = "synchroniz"  # "called a synchronizing CUDA operation"

    def __init__(self, audit: DeviceAudit) -> None:
        self.audit = audit
        self._catch = warnings.catch_warnings(record=True)

    def __enter__(self) -> None:
        self._before = torch.cuda.get_sync_debug_mode()
        self._caught = self._catch.__enter__()
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")

    def __exit__(self, *exc: object) -> None:
        torch.cuda.set_sync_debug_mode(self._before)
        self._catch.__exit__(None, None, None)
        for w in self._caught or []:
            if self.MARK in str(w.message):
                what = "a synchronizing CUDA operation (CUDA's sync debug mode)"
                self.audit.add(HOST_READ, what, f"{os.path.abspath(w.filename)}:{w.lineno}")
            else:  # not ours: given back to the warnings machinery
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)


def _has_bool_mask(index: Any) -> bool:
    items = index if isinstance(index, tuple | list) else (index,)
    return any(isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in items)


def _classify_call(func: Callable[..., Any], args: tuple, kwargs: dict) -> tuple[str, str] | None:
    """``(kind, what)`` for a Python-level torch call a GPU would pay for, else ``None``."""
    if func in _HOST_READS:
        return HOST_READ, _HOST_READS[func]
    if func in _DATA_DEPENDENT:
        return DATA_DEPENDENT, _DATA_DEPENDENT[func]
    if func is torch.where and len(args) + len(kwargs) == 1:
        return DATA_DEPENDENT, "torch.where(condition) with one argument"
    if func in (torch.repeat_interleave, torch.Tensor.repeat_interleave) and len(args) > 1:
        if isinstance(args[1], torch.Tensor):
            return DATA_DEPENDENT, "repeat_interleave by a tensor of repeats"
    if func in _INDEXING and len(args) > 1 and _has_bool_mask(args[1]):
        return DATA_DEPENDENT, "indexing with a boolean mask"
    if func in _FACTORIES and kwargs.get("device") is None:
        name = _FACTORIES[func]
        if name == "as_tensor" and args and isinstance(args[0], torch.Tensor):
            return None  # keeps the tensor's own device
        return DEFAULT_DEVICE, f"torch.{name}(...) without device="
    return None


def _classify_op(op: Any, args: tuple) -> tuple[str, str] | None:
    """``(kind, what)`` for an aten op that synchronises with the device, else ``None``."""
    packet = getattr(op, "overloadpacket", None)
    if packet in _SYNC_OPS:
        return _SYNC_OPS[packet]
    if packet in _INDEX_OPS and len(args) > 1 and _has_bool_mask(args[1]):
        return DATA_DEPENDENT, "indexing with a boolean mask"
    return None


def _is_torch(frame: Any) -> bool:
    return frame.f_code.co_filename.startswith(_TORCH_DIR)


#: torch's files that stand between a call and a mode's handler: ``handle_torch_function``, and the
#: wrappers of ``__torch_dispatch__``.
_PLUMBING = tuple(
    os.path.join(_TORCH_DIR, *parts)
    for parts in (
        ("overrides.py",),
        ("_compile.py",),
        ("_dynamo", "eval_frame.py"),
        ("utils", "_python_dispatch.py"),
    )
)


def _audited_caller(frame: Any) -> str | None:
    """``path:line`` of the code outside torch that made the call, or ``None`` for torch's own.

    Skips this module's handlers and torch's plumbing between a call and a mode (``_PLUMBING``). A
    Python-defined torch function (``torch.unique`` in torch/functional.py, ``Tensor.unique`` in
    torch/_tensor.py) reaches a mode through ``handle_torch_function`` from its own frames, which
    are skipped too. The next frame decides: a call made by torch's own code is not the audited
    code's.
    """
    through_handler = False
    while frame is not None and (
        os.path.abspath(frame.f_code.co_filename) == _THIS_FILE
        or frame.f_code.co_filename.startswith(_PLUMBING)
    ):
        through_handler |= frame.f_code.co_name == "handle_torch_function"
        frame = frame.f_back
    while through_handler and frame is not None and _is_torch(frame):
        frame = frame.f_back
    if frame is None or _is_torch(frame):
        return None
    return f"{os.path.abspath(frame.f_code.co_filename)}:{frame.f_lineno}"


class _CallMode(TorchFunctionMode):
    def __init__(self, audit: DeviceAudit) -> None:
        super().__init__()
        self.audit = audit

    def __torch_function__(self, func, types, args=(), kwargs=None):  # type: ignore[no-untyped-def]
        kwargs = kwargs or {}
        self.audit._record(_classify_call(func, args, kwargs), sys._getframe(1))
        return func(*args, **kwargs)


class _OpMode(TorchDispatchMode):
    def __init__(self, audit: DeviceAudit) -> None:
        super().__init__()
        self.audit = audit

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # type: ignore[no-untyped-def]
        self.audit._record(_classify_op(func, args), sys._getframe(1))
        return func(*args, **(kwargs or {}))


def audit_device_use(fn: Callable[[], Any], audit: DeviceAudit | None = None) -> DeviceAudit:
    """Run ``fn()`` and list its calls that a GPU would pay for (see the module docstring).

    Pass ``audit`` to gather the findings of several calls in one. ``fn``'s result is discarded;
    its exceptions propagate. Regions compiled with ``torch.compile`` are traced, not run
    op by op: audit the eager path.
    """
    audit = audit if audit is not None else DeviceAudit()
    with audit:
        fn()
    return audit
