"""A cell for one workflow run: a front end that holds none (the CLI, the demo, a bench script) opens
it here and it is closed when the run ends; the TUI passes the cell of its session instead.

The run's cancel event is the cell's stop latch: once set (Ctrl-C, the demo's stop), the guarded arm
drops every further setpoint and the arm is stopped within one cycle, as the TUI's stop key does."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

from app.cell_factory import open_cell
from app.config.schema import Profile
from app.errors import ConfigError
from app.hw.contracts import Cell


@contextlib.contextmanager
def cell_for(
    profile: Profile,
    cell: Cell | None,
    image_size_px: tuple[int, int] | None = None,
    cancel: threading.Event | None = None,
) -> Iterator[Cell]:
    """``cell`` itself (left open: its owner closes it), or a new one of ``profile`` whose stop latch is
    ``cancel``, closed afterwards."""
    if cell is not None:
        yield cell
        return
    opened = open_cell(profile, image_size_px, stop_event=cancel)
    try:
        yield opened
    finally:
        opened.close()


def require_shown_object(cell: Cell, object_name: str) -> None:
    """On the twin a job for another object than the one it shows would teach, collect or grasp the
    wrong thing: refuse it, naming the fix."""
    truth = cell.truth
    if truth is not None and object_name != truth.object_name:
        raise ConfigError(
            f"the twin shows the {truth.object_name}, not {object_name!r}: pick {truth.object_name!r}, "
            f"or restart with `python -m app tui --object {object_name}`"
        )
