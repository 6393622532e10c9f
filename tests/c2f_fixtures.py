"""What the coarse-to-fine and trials tests share: their twin profile's common part, and the CLI.

Each module adds its own ``[controller]`` / ``[trials]`` (and ``[collect.*]``, ``[train]``) sections to
:func:`twin_profile`; those values differ per test on purpose, so they stay in the test modules.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

# Fast (deterministic) clock, the cube, a small camera image and an 8 ms control cycle keep trials quick.
_TWIN_COMMON = """kind = "sim"
[sim]
clock = "fast"
[scene]
object = "cube"
[camera]
width_px = 160
height_px = 120
[motion]
period_s = 0.008
"""


def twin_profile(name: str, sections: str) -> str:
    """Profile TOML: ``name``, the common twin part, then the test's own ``sections``."""
    return f'\nname = "{name}"\n{_TWIN_COMMON}{sections.lstrip()}'


def write_profile(folder: Path, text: str) -> Path:
    path = folder / "profile.toml"
    path.write_text(text)
    return path


def cli(argv: list[str]) -> tuple[int, str]:
    """``python -m app ARGV`` in this process: the exit code and what it printed to stdout."""
    from app.cli import main  # here, not at import: the profile-only tests need not load the whole CLI

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue()


def teach_cube(profile: Path, data_root: Path | str, *extra: str) -> None:
    """``teach --from-object`` for the profile's cube, P0 saved under ``data_root``."""
    code, out = cli(["teach", "--profile", str(profile), "--object", "cube", "--from-object",
                     "--data-root", str(data_root), *extra])  # fmt: skip
    assert code == 0, out
