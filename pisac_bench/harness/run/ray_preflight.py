"""Before a sweep trains anything on Ray: is its run root the same place on every node?

A local root (a path) on a cluster of more than one alive node, or reached through ``ray://`` (the
driver is not on the cluster), is used only once it is shown to be shared: the driver writes a
nonce file under the root, one tiny task pinned to each alive node reads it and writes its own
beside it, and the driver reads those back. A store's URI gets the same probe through the store,
which checks every node's credentials and endpoint. A node that fails is named, with what to use
instead; the probe's files are removed.
"""

from __future__ import annotations

import contextlib
import secrets
import shutil
from pathlib import Path
from typing import Any

from pisac_bench.harness.records.store import RemoteStore, is_remote, local_path

__all__ = ["check_root_is_shared"]

PROBE_DIR = ".pisac-bench-probe"


def _read(root: str, rel: str) -> bytes | None:
    if is_remote(root):
        return RemoteStore(root).read_bytes(rel)
    path = local_path(root).absolute() / rel
    return path.read_bytes() if path.is_file() else None


def _write(root: str, rel: str, data: bytes) -> None:
    if is_remote(root):
        RemoteStore(root).write_bytes(rel, data)
        return
    path = local_path(root).absolute() / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


def _probe(root: str, nonce: str, node_id: str) -> str | None:
    """On one node: read the driver's nonce and answer beside it; None, or what went wrong."""
    try:
        seen = _read(root, f"{PROBE_DIR}/{nonce}")
    except Exception as error:  # credentials, endpoint, permissions: all a reason to refuse
        return f"cannot read {root}: {type(error).__name__}: {error}"
    if seen != nonce.encode():
        return f"does not see the driver's file under {root} (another filesystem there)"
    try:
        _write(root, f"{PROBE_DIR}/{nonce}-{node_id}", nonce.encode())
    except Exception as error:
        return f"cannot write under {root}: {type(error).__name__}: {error}"
    return None


def check_root_is_shared(ray: Any, root: str, address: str | None) -> None:
    """Refuse a root that is not one place for every alive node (see the module docstring).

    A local root on a single node reached directly (the driver on it) needs no probe.

    Raises:
        ValueError: a node cannot read or write the root; the message names it and the way on.
    """
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    nodes = [n for n in ray.nodes() if n.get("Alive")]
    remote_driver = str(address or "").startswith("ray://")
    if not is_remote(root) and len(nodes) <= 1 and not remote_driver:
        return
    nonce = secrets.token_hex(8)
    # The driver's own view: an absolute path, so the nodes cannot read it relative to their cwd.
    shown = root if is_remote(root) else str(local_path(root).absolute())
    _write(shown, f"{PROBE_DIR}/{nonce}", nonce.encode())
    try:
        probe = ray.remote(num_cpus=0)(_probe)
        pending = {
            n["NodeID"]: probe.options(
                scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)
            ).remote(shown, nonce, n["NodeID"])
            for n in nodes
        }
        problems: dict[str, str | None] = {}
        for node, ref in pending.items():
            try:
                problems[node] = ray.get(ref, timeout=120)
            except Exception as error:  # the node died, or its probe could not be scheduled
                problems[node] = f"its probe task failed: {type(error).__name__}: {error}"
        for node, problem in problems.items():
            if problem is None and _read(shown, f"{PROBE_DIR}/{nonce}-{node}") != nonce.encode():
                problems[node] = f"wrote its answer under {shown}, which the driver does not see"
    finally:
        if is_remote(shown):
            RemoteStore(shown).delete(PROBE_DIR)
        else:
            with contextlib.suppress(OSError):
                shutil.rmtree(Path(shown) / PROBE_DIR)
    bad = {node: p for node, p in problems.items() if p is not None}
    if bad:
        lines = "\n".join(f"  node {node[:12]}: {problem}" for node, problem in bad.items())
        raise ValueError(
            f"the sweep's root {root} is not shared by the Ray cluster's {len(nodes)} nodes:\n{lines}\n"
            "Use a filesystem mounted at the same path on every node (NFS), or an object store "
            "(--root s3://bucket/prefix, with the same credentials and endpoint on every node)"
        )
