"""Shared fixtures (kept minimal: each test module builds what it needs)."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.config import load_profile

SIM_PROFILE = Path(__file__).resolve().parents[1] / "profiles" / "sim.toml"

# Modules marked ``slow``: the end-to-end ones (a twin in real time, a training, the TUI, the protocol
# emulators in subprocesses), each 5 s or more of a full run on the 2-core VM (pytest --durations=0).
# `pytest -m "not slow"` runs the rest, the fast subset (about a minute, serially).
SLOW_MODULES = frozenset(
    {
        "test_c2f_controller", "test_c2f_twin", "test_cli_sim", "test_collect_families", "test_collect_kill",
        "test_collect_labels", "test_contract_arm", "test_dataset_crash", "test_demo", "test_doctor",
        "test_emulated_cell", "test_learn_calibration", "test_learn_train", "test_rg6_driver",
        "test_rg6_emulator", "test_trials_cli", "test_tui_cell_teach", "test_tui_collect",
        "test_tui_collect_vary", "test_tui_forms", "test_tui_keys", "test_tui_real", "test_tui_stop",
        "test_tui_train", "test_tui_trials", "test_ur_driver", "test_ur_faults", "test_ur_rtde_client",
        "test_servo_process", "test_tui_recovery", "test_scale_ray",
    }
)  # fmt: skip


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module is not None and item.module.__name__.rsplit(".", 1)[-1] in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)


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
