"""Shared fixtures (kept minimal: each test module builds what it needs)."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.config import load_profile

SIM_PROFILE = Path(__file__).resolve().parents[1] / "profiles" / "sim.toml"


@pytest.fixture(scope="session")
def sim_profile():
    """The shipped twin profile, profiles/sim.toml."""
    return load_profile(SIM_PROFILE)


@pytest.fixture(scope="module")
def cell(sim_profile):
    """The shipped twin rendering 64x48, one per test module (a module may define its own ``cell``)."""
    from app.sim import build_twin_cell  # here, not at import: modules that never use the twin skip MuJoCo

    twin = build_twin_cell(sim_profile, image_size_px=(64, 48))
    yield twin
    twin.close()
