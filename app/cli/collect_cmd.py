"""``python -m app collect``: self-supervised data collection around an object's P0.

    python -m app collect --profile sim --object cube --family cone [--samples N] [--seed S]
    python -m app collect --resume data/datasets/cube/cone/<run>       # continue a stopped run

A progress bar goes to stderr; with --json one summary object goes to stdout (ok, samples, dir,
seconds, rate). Ctrl-C brakes the arm to rest and leaves the dataset resumable (exit code 130).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from app.cell_factory import MonotonicClock, open_cell, profile_for_object  # noqa: F401 (MonotonicClock: re-export)
from app.cli.output import add_common, emit
from app.config import load_profile
from app.control.collection.collect import CollectProgress, collect
from app.control.collection.trajectories import FAMILIES, family_config
from app.errors import ConfigError
from app.workflows.dataset_runs import (
    collection_profile,
    open_writer,
    read_run_meta,
    render_size_px,
    resume_writer,
)
from app.workflows.p0_store import DEFAULT_DATA_ROOT, load_p0

log = logging.getLogger(__name__)

EXIT_INTERRUPTED = 130


def build_cell(profile: Any, image_size_px: tuple[int, int] | None = None) -> Any:
    """The twin (its ``TwinCell``, rendering at ``image_size_px``) or the connected real cell (``kind``)."""
    cell = open_cell(profile, image_size_px)
    return cell if cell.twin is None else cell.twin  # the twin helpers (object pose, placing) stay reachable


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "collect",
        help="collect a labelled dataset around P0",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )
    add_common(parser, profile=False)
    parser.add_argument(
        "--profile", default=None, help="profile name or TOML path (default sim; on resume the run's)"
    )
    parser.add_argument("--object", default=None, help="object name (its P0 must be taught)")
    parser.add_argument("--family", choices=FAMILIES, default=None, help="trajectory family")
    parser.add_argument(
        "--samples", type=int, default=None, help="dataset size (default: the family's samples)"
    )
    parser.add_argument(
        "--out", default=None, help="dataset folder (default DATA_ROOT/datasets/OBJECT/FAMILY/RUN)"
    )
    parser.add_argument("--seed", type=int, default=None, help="trajectory seed (default 0; fixed on resume)")
    parser.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR")
    parser.add_argument("--data-root", default=str(DEFAULT_DATA_ROOT), help="data folder (default ./data)")
    parser.set_defaults(func=run)


class ProgressBar:
    """One stderr line: samples, rate and ETA (rewritten in place on a terminal, else every 2 s)."""

    def __init__(self, stream=None) -> None:
        self.stream = sys.stderr if stream is None else stream  # bound at call time, not import time
        self.tty = self.stream.isatty()
        self._last_line_s = 0.0

    def __call__(self, p: CollectProgress) -> None:
        now = time.monotonic()
        if not self.tty and now - self._last_line_s < 2.0 and p.samples < p.target:
            return
        self._last_line_s = now
        width = 30
        filled = int(width * min(1.0, p.samples / max(1, p.target)))
        eta = "--" if p.eta_s is None else f"{p.eta_s:.0f}s"
        line = (
            f"[{'#' * filled}{'.' * (width - filled)}] {p.samples}/{p.target} samples "
            f"{p.rate_sps:.1f}/s ETA {eta} segment {p.segment_id}"
        )
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def done(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


@contextlib.contextmanager
def sigint_sets(event: threading.Event) -> Iterator[None]:
    """First Ctrl-C: set ``event`` (the arm brakes and the run ends cleanly); second: interrupt."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame) -> None:
        if event.is_set():
            raise KeyboardInterrupt
        event.set()
        print("\nstopping: braking the arm to rest (Ctrl-C again to abort)", file=sys.stderr)

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _run_profile(meta: dict[str, Any]) -> str:
    """The profile a run was collected with: its file if it is still there, else its name."""
    path = meta.get("profile_path")
    return path if path and Path(path).is_file() else meta["profile_name"]


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    """Object, family, profile, samples and seed, from the options or the resumed run's meta."""
    if args.resume:
        meta = read_run_meta(args.resume)
        if args.seed is not None and args.seed != meta["seed"]:
            raise ConfigError(
                f"--seed {args.seed} differs from the run's seed {meta['seed']}: omit --seed on resume"
            )
        return {
            "object": args.object or meta["object"],
            "family": args.family or meta["family"],
            "profile": args.profile or _run_profile(meta),
            "samples": args.samples or meta["requested_samples"],
            "seed": meta["seed"],
        }
    missing = [opt for opt, value in (("--object", args.object), ("--family", args.family)) if not value]
    if missing:
        raise ConfigError(f"collect needs {' and '.join(missing)} (or --resume DIR to continue a run)")
    return {"object": args.object, "family": args.family, "profile": args.profile or "sim",
            "samples": args.samples, "seed": 0 if args.seed is None else args.seed}  # fmt: skip


def run(args: argparse.Namespace) -> int:
    s = _settings(args)
    profile = collection_profile(profile_for_object(load_profile(s["profile"]), s["object"]))
    n = s["samples"] or family_config(profile.collect, s["family"]).samples
    if n < 1:
        raise ConfigError(f"--samples {n} must be at least 1")
    p0 = load_p0(args.data_root, s["object"], profile_arg=s["profile"])
    if args.resume:
        writer = resume_writer(profile, p0, args.resume, s["family"], n)
    else:
        writer = open_writer(profile, p0, s["family"], n, s["seed"], args.out, args.data_root, profile.kind)
    stop = threading.Event()
    bar = ProgressBar()
    try:
        cell = build_cell(profile, render_size_px(profile))
        try:
            with sigint_sets(stop):
                result = collect(cell, profile, p0, s["family"], n, writer, bar, stop)
        finally:
            bar.done()
            cell.close()
    finally:
        writer.close(end=writer.count >= n)
    summary = {
        "ok": result.complete,
        "samples": result.samples,
        "dir": str(writer.dir),
        "seconds": round(result.seconds, 3),
        "rate": round(result.rate_sps, 2),
        **{k: v for k, v in result.summary().items() if k not in ("samples", "seconds", "rate_sps")},
    }
    if not result.complete:
        summary["resume"] = f"python -m app collect --resume {writer.dir}"
    human = (
        f"{result.samples}/{n} samples in {writer.dir} ({result.added} new in {result.seconds:.1f} s, "
        f"{result.rate_sps:.1f}/s)" + ("" if result.complete else f"; continue with: {summary['resume']}")
    )
    code = emit(args, summary, human)
    return EXIT_INTERRUPTED if result.stopped and not result.complete else code
