"""The resolved settings of a protocol environment: task, observations, and the wrappers' sizes."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

__all__ = ["EnvSettings", "ObsKind"]

ObsKind = Literal["pixels", "states"]


@dataclass(frozen=True)
class EnvSettings:
    """The resolved settings of an environment built by :func:`make_env`.

    ``off_protocol`` is True when the task is not one of the 9 benchmark tasks or any setting
    differs from the protocol; ``off_protocol_reasons`` says which.
    """

    task: str
    obs: ObsKind
    action_repeat: int
    frame_stack: int
    image_height: int
    image_width: int
    camera_id: int
    off_protocol_reasons: tuple[str, ...] = field(default=())
    protocol: str = "pisac"
    """The protocol (:data:`pisac_bench.tasks.PROTOCOLS`) the settings were resolved against."""

    @property
    def off_protocol(self) -> bool:
        """Whether results of this env can be compared with the protocol's."""
        return bool(self.off_protocol_reasons)
