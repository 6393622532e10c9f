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
