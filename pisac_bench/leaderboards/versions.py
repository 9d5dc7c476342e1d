"""The package versions behind measured entries, and the note when a comparison mixes simulators.

A measured entry's runs keep the versions of mujoco, dm-control and torch they were made with
(``provenance.runs[*].versions``, from each run record's config.json). A seeded CPU run repeats
bit for bit only under the same mujoco and dm-control (and torch, and torch threads): across
simulator releases, scores move by run-to-run noise (docs/reproducing.md), so ``compare`` and
``render`` say so wherever they put measured entries of different simulator versions side by side.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

__all__ = ["RECORDED_PACKAGES", "SIMULATOR_PACKAGES", "run_versions", "simulator_note"]

#: The packages whose versions a measured entry keeps per run.
RECORDED_PACKAGES = ("mujoco", "dm-control", "torch")
#: Those whose release changes the simulated episodes.
SIMULATOR_PACKAGES = ("mujoco", "dm-control")


def run_versions(record_versions: dict[str, str]) -> dict[str, str]:
    """The versions a measured entry keeps of one run, from its record's ``versions``.

    >>> run_versions({"python": "3.11.7", "torch": "2.13.0", "mujoco": "4.0.1", "dm-control": "1.0.52"})
    {'mujoco': '4.0.1', 'dm-control': '1.0.52', 'torch': '2.13.0'}
    """
    return {name: record_versions.get(name, "unknown") for name in RECORDED_PACKAGES}


def _simulators(entry: dict[str, Any]) -> set[tuple[str, ...]]:
    provenance = entry["provenance"]
    if provenance.get("kind") != "measured":
        return set()
    return {
        tuple(run.get("versions", {}).get(name, "unknown") for name in SIMULATOR_PACKAGES)
        for run in provenance.get("runs", [])
    }


def simulator_note(entries: Iterable[dict[str, Any]]) -> str | None:
    """A note when the measured ``entries`` were made under more than one mujoco/dm-control, or None.

    >>> def entry(mujoco):
    ...     run = {"versions": {"mujoco": mujoco, "dm-control": "1.0.52"}}
    ...     return {"provenance": {"kind": "measured", "runs": [run]}}
    >>> simulator_note([entry("4.0.1"), entry("4.0.1")]) is None
    True
    >>> print(simulator_note([entry("4.0.1"), entry("4.1.0")]))
    note: these measured entries were made under different simulators (mujoco 4.0.1 with dm-control 1.0.52; mujoco 4.1.0 with dm-control 1.0.52): seeded runs do not repeat across simulator releases, so differences of the size of run-to-run noise are not the agents'
    """
    found = set().union(*(_simulators(e) for e in entries))
    if len(found) < 2:
        return None
    described = "; ".join(f"mujoco {m} with dm-control {d}" for m, d in sorted(found))
    return (
        f"note: these measured entries were made under different simulators ({described}): seeded "
        "runs do not repeat across simulator releases, so differences of the size of run-to-run "
        "noise are not the agents'"
    )
