"""Shared CLI plumbing: the ``--profile``/``--json`` options and the one-JSON-object-last-line rule."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np


def add_common(parser: argparse.ArgumentParser, profile: bool = True) -> None:
    if profile:
        parser.add_argument("--profile", default="sim", help="profile name from profiles/ or a TOML path")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout (last line)")


def add_twin_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--twin", action="store_true",
        help="dry run: the same job on the twin built from this (real) profile and its saved P0; nothing "
        "connects; reports reach, joint limits, singularities, safety-box refusals, table contacts and "
        "the duration (DATA_ROOT/dry_runs/)",
    )  # fmt: skip


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


def emit(args: argparse.Namespace, result: dict[str, Any], human: str | None = None) -> int:
    """Print the result (JSON on stdout with --json, else the human text) and return the exit code.

    A result with ``"ok": false`` gives exit code 1, so the exit code always agrees with the JSON.
    """
    if getattr(args, "json", False):
        sys.stdout.write(json.dumps(result, default=_default) + "\n")
    elif human is not None:
        sys.stdout.write(human.rstrip("\n") + "\n")
    sys.stdout.flush()
    return 0 if result.get("ok", True) else 1


def emit_error(args: argparse.Namespace, exc: Exception) -> int:
    print(f"error: {exc}", file=sys.stderr)
    if getattr(args, "json", False):
        sys.stdout.write(
            json.dumps({"ok": False, "error": str(exc), "error_type": type(exc).__name__}) + "\n"
        )
    return 2
