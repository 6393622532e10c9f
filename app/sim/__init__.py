"""The MuJoCo twin of the cell: a model generated from our own code, devices behind the contracts.

``build_twin_cell(profile)`` is the entry point. Exports load lazily so that importing a submodule
(``app.sim.emulators`` for one) does not pull in MuJoCo.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

# Offscreen rendering without a display: EGL (Mesa llvmpipe on a CPU-only machine). Set before mujoco loads.
os.environ.setdefault("MUJOCO_GL", "egl")

if TYPE_CHECKING:
    from app.sim.cell import TwinCell, build_twin_cell
    from app.sim.scene_objects import OBJECT_NAMES

__all__ = ["OBJECT_NAMES", "TwinCell", "build_twin_cell"]


def __getattr__(name: str) -> Any:
    if name in ("TwinCell", "build_twin_cell"):
        from app.sim import cell

        return getattr(cell, name)
    if name == "OBJECT_NAMES":
        from app.sim.scene_objects import OBJECT_NAMES

        return OBJECT_NAMES
    raise AttributeError(f"module 'app.sim' has no attribute {name!r}")
