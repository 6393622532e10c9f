"""The shared ``main()`` of the emulator processes: argument parsing, logging to stderr, exit codes."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable

from app.errors import AppError


def run_main(
    prog: str,
    description: str,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    run: Callable[[argparse.Namespace], int],
    argv: list[str] | None = None,
) -> int:
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_arguments(parser)
    parser.add_argument("-v", "--verbose", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    try:
        return run(args)
    except AppError as exc:
        sys.stderr.write(f"error: {exc}\n")  # a process entry point: its output is the CLI's
        return 2
    except KeyboardInterrupt:
        return 130
