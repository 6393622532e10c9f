"""The layering of docs/ARCHITECTURE.md, checked on the import statements of the source files (ast):

- nothing below the front ends imports Textual (only app/ui and app/cli/tui_cmd.py may);
- app/ui never imports ur_rtde, pymodbus or mujoco (it reaches devices through app.hw / app.sim);
- app/dataset and app/learn import nothing of app.hw, app.sim or app.control.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

APP = Path(__file__).resolve().parents[1] / "app"
VENDOR_SDKS = ("rtde_control", "rtde_receive", "rtde_io", "ur_rtde", "pymodbus", "mujoco")
TEXTUAL = ("textual", "textual_plotext")


def imported_modules(path: Path) -> set[str]:
    """Every module an ``import`` or ``from ... import`` in the file names (relative ones resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = ".".join(path.relative_to(APP.parent).with_suffix("").parts[:-1])
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


def _sources(*parts: str) -> list[Path]:
    return sorted((APP.joinpath(*parts)).rglob("*.py"))


def _offenders(files: list[Path], forbidden: tuple[str, ...]) -> list[str]:
    bad = []
    for path in files:
        for name in sorted(imported_modules(path)):
            if any(name == f or name.startswith(f + ".") for f in forbidden):
                bad.append(f"{path.relative_to(APP.parent)} imports {name}")
    return bad


def test_the_scan_sees_imports():
    found = imported_modules(APP / "ui" / "app.py")
    assert "textual.app" in found and "app.ui.session" in found
    assert "app.workflows.p0_store" in imported_modules(APP / "ui" / "workflows.py")


def test_nothing_below_the_ui_imports_textual():
    front_end = {APP / "cli" / "tui_cmd.py", *_sources("ui")}
    below = [p for p in _sources() if p not in front_end]
    assert len(below) > 20
    assert _offenders(below, TEXTUAL) == []


def test_the_ui_never_imports_vendor_sdks_or_mujoco():
    files = [*_sources("ui"), APP / "cli" / "tui_cmd.py"]
    assert _offenders(files, VENDOR_SDKS) == []


@pytest.mark.parametrize("package", ["dataset", "learn"])
def test_data_and_learning_know_nothing_of_robots(package):
    assert _sources(package)
    assert _offenders(_sources(package), ("app.hw", "app.sim", "app.control")) == []


UPPER = {
    "hw": ("app.control", "app.workflows", "app.ui", "app.cli", "app.cell_factory", "app.doctor"),
    "sim": ("app.control", "app.workflows", "app.ui", "app.cli", "app.cell_factory", "app.doctor"),
    "control": ("app.workflows", "app.ui", "app.cli", "app.cell_factory", "app.doctor"),
    "workflows": ("app.ui", "app.cli"),
    "ui": ("app.cli",),
}


@pytest.mark.parametrize("package", sorted(UPPER))
def test_no_layer_imports_one_above_it(package):
    assert _sources(package)
    assert _offenders(_sources(package), UPPER[package]) == []


def test_the_cli_does_not_import_the_ui_except_to_start_it():
    files = [p for p in _sources("cli") if p.name != "tui_cmd.py"]
    assert _offenders(files, ("app.ui",)) == []


CONTROL_PACKAGES = ("motion", "collection", "grasping", "trials")


def test_control_packages_import_each_other_only_through_their_exports():
    """``from app.control.grasping import X``, never ``app.control.grasping.servo`` from another package;
    and motion, the lowest, imports none of the others."""
    bad = []
    for package in CONTROL_PACKAGES:
        for path in _sources("control", package):
            for name in imported_modules(path):
                parts = name.split(".")
                if len(parts) < 3 or parts[:2] != ["app", "control"] or parts[2] not in CONTROL_PACKAGES:
                    continue
                other = parts[2]
                if other == package:
                    continue
                exported = len(parts) == 3 or (
                    len(parts) == 4 and not (APP / "control" / other / f"{parts[3]}.py").exists()
                )
                if not exported or (package == "motion"):
                    bad.append(f"{path.relative_to(APP.parent)} imports {name}")
    assert bad == []


def test_ground_truth_is_reached_only_through_cell_truth():
    """No ``getattr(cell, "object_pose_in_base")`` style tests of what a cell is (GroundTruth instead)."""
    import re

    probe = re.compile(
        r"(getattr|hasattr)\([^)]*[\"'](object_pose_in_base|place_object)[\"']|twin: Any|twin="
    )
    bad = []
    for path in _sources("control") + _sources("workflows"):
        bad += [f"{path.relative_to(APP.parent)}: {m.group(0)}" for m in probe.finditer(path.read_text())]
    assert bad == []


def test_the_guarded_arm_is_built_only_by_the_cell_factory():
    """One guarded arm per cell (stop latch + safety filter): built in app/cell_factory.py, nowhere else in
    the application; the rest reaches it through the cell (``guarded_arm(cell)``)."""
    import re

    construction = re.compile(r"\b(GuardedArm|SafeArm|StopLatch)\(")
    motion = APP / "control" / "motion"
    bad = []
    for path in _sources():
        if path == APP / "cell_factory.py" or path.parent == motion:
            continue
        bad += [
            f"{path.relative_to(APP.parent)}: {m.group(0)}" for m in construction.finditer(path.read_text())
        ]
    factory = (APP / "cell_factory.py").read_text()
    assert factory.count("GuardedArm(") == 1 and bad == []
