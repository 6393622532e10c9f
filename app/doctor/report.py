"""What the doctor found: one ``DeviceCheck`` per device and the ``DoctorReport`` over them.

Apart from the checks so that a front end (the CLI's report, the TUI) needs only these shapes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any


@dataclass
class DeviceCheck:
    """What the doctor found about one device."""

    device: str  # arm, gripper, camera
    address: str
    reachable: bool = False
    ok: bool = False
    message: str = ""  # the first problem and what to do ("" when ok)
    info: dict[str, Any] = field(default_factory=dict)  # identity and state
    move: dict[str, Any] | None = None  # what --move did
    latency: dict[str, Any] | None = None  # what --camera-latency measured (the camera's check)
    warnings: list[str] = field(default_factory=list)  # worth fixing, but the device works

    def fail(self, message: str) -> None:
        if self.ok or not self.message:
            self.message = message
        self.ok = False

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class DoctorReport:
    profile: str
    kind: str
    moved: bool
    devices: list[DeviceCheck]
    source_path: str = ""  # the profile file, where --camera-latency writes camera.latency_s

    @property
    def ok(self) -> bool:
        return all(d.ok for d in self.devices)

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "profile": self.profile, "kind": self.kind, "move": self.moved,
                "devices": {d.device: d.to_dict() for d in self.devices}}  # fmt: skip
