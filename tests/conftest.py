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
