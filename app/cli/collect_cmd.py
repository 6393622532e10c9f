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

from app.cli.output import add_common, emit
from app.config import load_profile
from app.control.collection import FAMILIES, CollectProgress
from app.errors import ConfigError
from app.workflows.collect import collect_dataset, resume_settings
from app.workflows.p0_store import DEFAULT_DATA_ROOT
from app.workflows.paths import Paths

log = logging.getLogger(__name__)

EXIT_INTERRUPTED = 130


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


def run(args: argparse.Namespace) -> int:
    if args.resume:
        resumed = resume_settings(args.resume)
        if args.seed is not None and args.seed != resumed.seed:
            raise ConfigError(
                f"--seed {args.seed} differs from the run's seed {resumed.seed}: omit --seed on resume"
            )
        profile_arg = args.profile or resumed.profile
        object_name, family = resumed.object_name, resumed.family
    else:
        missing = [opt for opt, value in (("--object", args.object), ("--family", args.family)) if not value]
        if missing:
            raise ConfigError(f"collect needs {' and '.join(missing)} (or --resume DIR to continue a run)")
        profile_arg, object_name, family = args.profile or "sim", args.object, args.family
    if args.samples is not None and args.samples < 1:
        raise ConfigError(f"--samples {args.samples} must be at least 1")
    stop = threading.Event()
    bar = ProgressBar()
    try:
        with sigint_sets(stop):
            outcome = collect_dataset(
                load_profile(profile_arg), Paths(data_root=Path(args.data_root)), object_name, family,
                samples=args.samples, seed=0 if args.seed is None else args.seed, out=args.out,
                resume_dir=args.resume, cancel=stop, progress=bar, profile_arg=profile_arg,
            )  # fmt: skip
    finally:
        bar.done()
    result, folder, n = outcome.result, outcome.dir, outcome.target
    summary = {
        "ok": result.complete,
        "samples": result.samples,
        "dir": str(folder),
        "seconds": round(result.seconds, 3),
        "rate": round(result.rate_sps, 2),
        **{k: v for k, v in result.summary().items() if k not in ("samples", "seconds", "rate_sps")},
    }
    if not result.complete:
        summary["resume"] = f"python -m app collect --resume {folder}"
    human = (
        f"{result.samples}/{n} samples in {folder} ({result.added} new in {result.seconds:.1f} s, "
        f"{result.rate_sps:.1f}/s)" + ("" if result.complete else f"; continue with: {summary['resume']}")
    )
    code = emit(args, summary, human)
    return EXIT_INTERRUPTED if result.stopped and not result.complete else code
