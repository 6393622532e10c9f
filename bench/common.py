"""Shared setup of the method benchmarks: the demo's profile, P0 on the twin, the machine line.

The benchmarks use the models of a model store (default ``models/``, the shipped ones, trained by
``python -m app demo --install-models``) and the profile they were trained under: the condition with
the recipe of ``profiles/demo-recipe.toml`` (its collection's [randomize] replaced by the condition's).
P0 is taught from the twin's object into a scratch data root: the same pose the demo taught (it
depends on the profile only).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from app.config import load_profile
from app.workflows.demo import PRESETS, demo_profile, trial_profile
from app.workflows.paths import Paths
from app.workflows.teach import ensure_p0

PAPER_SUCCESS = {  # Table (real robot), success rate %: object -> (no rotation, +-30 deg yaw)
    "cube": (66.6, 36.4),
    "cylinder": (63.6, 55.5),
    "prism": (35.2, 25.0),
}


def bench_profile(object_name: str = "cube", profile_name: str = "sim", with_yaw: bool = False) -> Any:
    """The demo's profile (``with_yaw``: its rotation-family variant, ``demo --yaw``)."""
    condition = load_profile(profile_name)
    demo = demo_profile(condition, PRESETS["default"], object_name, with_yaw=with_yaw)
    return trial_profile(demo, condition)


def twin_p0(profile: Any, object_name: str, data_root: Path | None = None) -> Any:
    """The object's P0 taught from the twin's object into ``data_root`` (default: a scratch folder)."""
    root = data_root or Path(tempfile.mkdtemp(prefix="bench-p0-"))
    return ensure_p0(profile, Paths(data_root=root), object_name)


class StealMeter:
    """The share of CPU time the hypervisor took from this VM (``steal`` in /proc/stat) between
    ``start`` and ``share``: a servo period lost there is the host's, not the loop's."""

    def __init__(self) -> None:
        self._start = self._read()

    @staticmethod
    def _read() -> tuple[int, int]:
        try:
            with open("/proc/stat") as stat:
                fields = [int(v) for v in stat.readline().split()[1:]]
        except (OSError, ValueError):
            return 0, 0
        return (fields[7] if len(fields) > 7 else 0), sum(fields)

    def share(self) -> float:
        steal, total = self._read()
        d_total = total - self._start[1]
        return (steal - self._start[0]) / d_total if d_total > 0 else 0.0


def machine_line() -> str:
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return f"machine: {os.cpu_count()} CPU cores, no GPU; load average {load} (1, 5, 15 min)"
