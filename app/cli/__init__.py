"""``python -m app``: the headless CLI. Progress and logs go to stderr; ``--json`` prints one JSON object
on stdout as the last line. With no arguments the operator's terminal UI opens on the default profile.

Each subcommand lives in its own module exposing ``register(subparsers)``; add it to ``COMMAND_MODULES``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from app.errors import AppError

COMMAND_MODULES = [
    "app.cli.sim_cmd",
    "app.cli.dataset_cmd",
    "app.cli.learn_cmd",
    "app.cli.teach_cmd",
    "app.cli.collect_cmd",
    "app.cli.emulate_cmd",
    "app.cli.doctor_cmd",
    "app.cli.trials_cmd",
    "app.cli.demo_cmd",
    "app.cli.tui_cmd",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m app",
        description="Self-supervised visual grasping for a UR5e + RG6: twin, real cell, learning, "
        "operator UI. With no command the operator's terminal UI opens.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    if args.command is None:
        if "app.cli.tui_cmd" in COMMAND_MODULES:
            return parser.parse_args(["tui"]).func(parser.parse_args(["tui"]))
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except AppError as exc:
        from app.cli.output import emit_error

        return emit_error(args, exc)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
