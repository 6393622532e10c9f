"""``python -m app tui [--profile P] [--object NAME] [--twin]``: the operator's terminal UI (``python -m app``
with no command).

While the UI runs, log records go to the UI's Logs pane instead of stderr (the terminal belongs to it).
Quitting (ctrl+q) stops every job and the arm, then closes camera, gripper and arm. ``--twin`` starts a
real profile in dry-run mode (``w`` in the UI): the twin built from it and its saved P0, nothing connects.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from app.workflows.p0_store import DEFAULT_DATA_ROOT


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "tui", help="open the operator's terminal UI", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--profile", default="sim", help="profile name from profiles/ or a TOML path")
    parser.add_argument("--object", default=None, help="twin: the object it shows (default scene.object)")
    parser.add_argument("--data-root", default=str(DEFAULT_DATA_ROOT), help="data folder (default ./data)")
    parser.add_argument("--models-root", default="models", help="model store root (default ./models)")
    parser.add_argument(
        "--trials-root", default=None, help="trial logs (default: the profile's trials.log_dir)"
    )
    parser.add_argument(
        "--twin", action="store_true",
        help="start in dry-run mode: the twin built from this real profile (and the saved P0 of --object); "
        "teach, collect and trials run as dry runs, nothing connects to the robot; w connects the real cell",
    )  # fmt: skip
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.cell_factory import profile_for_object
    from app.config import load_profile
    from app.ui import dry_run
    from app.ui.app import OperatorApp
    from app.ui.messages import BufferLogHandler
    from app.ui.session import Session

    profile = load_profile(getattr(args, "profile", "sim"))
    profile = profile_for_object(profile, getattr(args, "object", None))  # the twin shows that object
    session = Session(
        profile,
        data_root=Path(getattr(args, "data_root", DEFAULT_DATA_ROOT)),
        models_root=Path(getattr(args, "models_root", "models")),
        trials_root=getattr(args, "trials_root", None),
    )
    if getattr(args, "twin", False):
        dry_run.start_in_dry_run(session, getattr(args, "object", None))
    root = logging.getLogger()
    console_handlers = [h for h in root.handlers if isinstance(h, logging.StreamHandler)]
    for handler in console_handlers:  # stderr would scribble over the UI
        root.removeHandler(handler)
    buffer = BufferLogHandler(level=root.level or logging.INFO)
    try:
        code = OperatorApp(session, buffer).run()
    finally:
        session.shutdown()
        for h in console_handlers:
            root.addHandler(h)
    return int(code or 0)
