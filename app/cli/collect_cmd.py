"""``python -m app collect``: self-supervised data collection around an object's P0.

    python -m app collect --profile sim --object cube --family cone [--samples N] [--seed S]
    python -m app collect --resume data/datasets/cube/cone/<run>       # continue a stopped run
    python -m app collect --profile real --object cube --family cone --vary-every 25   # pause to vary

A progress bar goes to stderr; with --json one summary object goes to stdout (ok, samples, dir,
seconds, rate). Ctrl-C brakes the arm to rest and leaves the dataset resumable (exit code 130).
``--vary-every N`` (``collect.vary_every_segments``) pauses every N segments with the arm at rest and asks
on stderr for the lighting or the clutter to be changed: Enter goes on, ``q`` + Enter (or end of input)
stops, resumable (exit code 130). It needs a terminal on stdin; a resume keeps the run's setting.
``--workers N`` collects on the twin in shards on N Ray workers (``--ray-address ADDR``: on a cluster),
merged into one dataset, the same at any N (README, "Scaling out"); resume such a run with --workers.
``--twin`` dry-runs a real profile's collection on the twin (use a small --samples): see dry_run.json and
dry_run_paths.png under DATA_ROOT/dry_runs/.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import queue
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from app.cli.output import add_common, add_twin_flag, emit
from app.config import load_profile
from app.control.collection import FAMILIES, CollectProgress, VaryPrompt
from app.errors import ConfigError
from app.scale import SHARD_SEGMENTS, ScaleOptions, ScaleProgress
from app.workflows.collect import collect_dataset, resume_settings, with_vary_every
from app.workflows.dry_run_jobs import dry_run_collect
from app.workflows.p0_store import DEFAULT_DATA_ROOT
from app.workflows.paths import Paths

log = logging.getLogger(__name__)

EXIT_INTERRUPTED = 130
VARY_REASON = "collect --vary-every"
STOP_ANSWERS = ("q", "quit", "s", "stop")
ANSWER_POLL_S = 0.1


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
    parser.add_argument(
        "--vary-every", type=int, default=None, metavar="N",
        help="pause every N segments for the operator to vary the scene (lighting, clutter), Enter to go "
        "on; needs a terminal; 0 = never (default: the profile's collect.vary_every_segments; on resume "
        "the run's)",
    )  # fmt: skip
    parser.add_argument(
        "--derive-region", action=argparse.BooleanOptionalAction, default=None,
        help="size the family's region from the profile's trial condition (placement, start height, yaw "
        "range) instead of [collect.*]; says what it derived and why (default collect.derive_region)",
    )  # fmt: skip
    parser.add_argument(
        "--residuals-from", default=None, metavar="LOG",
        help="with --derive-region, planar families: a trial log whose coarse-stage errors (their p99) "
        "size the square",
    )  # fmt: skip
    parser.add_argument("--data-root", default=str(DEFAULT_DATA_ROOT), help="data folder (default ./data)")
    add_scale_flags(parser, "collect the run in shards of segments, each on its own twin")
    parser.add_argument(
        "--shard-segments", type=int, default=None, metavar="S",
        help=f"with --workers: segments per shard of a new run (default {SHARD_SEGMENTS}; a resume keeps "
        "the run's); smaller shards spread a small collection over more workers",
    )  # fmt: skip
    add_twin_flag(parser)
    parser.set_defaults(func=run)


def add_scale_flags(parser: argparse.ArgumentParser, what: str) -> None:
    """``--workers N`` / ``--ray-address ADDR``: the job on Ray workers (app/scale)."""
    parser.add_argument(
        "--workers", type=int, default=None, metavar="N",
        help=f"{what}, on N Ray workers (a local Ray unless --ray-address); the result is the same at "
        "any N (default: one process, no Ray)",
    )  # fmt: skip
    parser.add_argument(
        "--ray-address", default=None, metavar="ADDR",
        help="join this Ray cluster (host:port of its head) instead of starting a local one; without "
        "--workers, one worker per CPU of the cluster",
    )  # fmt: skip


def scale_options(args: argparse.Namespace) -> ScaleOptions | None:
    shard = getattr(args, "shard_segments", None)
    scale = ScaleOptions.of(getattr(args, "workers", None), getattr(args, "ray_address", None), shard)
    if scale is None and shard is not None:
        raise ConfigError("--shard-segments sizes the shards of --workers: give --workers N as well")
    return scale


class ProgressBar:
    """One stderr line: samples, rate and ETA (rewritten in place on a terminal, else every 2 s)."""

    def __init__(self, stream=None) -> None:
        self.stream = sys.stderr if stream is None else stream  # bound at call time, not import time
        self.tty = self.stream.isatty()
        self._last_line_s = 0.0
        self._workers = ""

    def workers(self, p: ScaleProgress) -> None:
        """The workers' share of the line (``on_scale``): the one bar shows every worker's samples."""
        self._workers = f" | {len(p.running)}/{p.workers} workers busy, {p.done} shards merged"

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
            f"{p.rate_sps:.1f}/s ETA {eta} segment {p.segment_id}{self._workers}"
        )
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def done(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


class TerminalPrompt:
    """The CLI's ``on_vary``: the request on stderr, then Enter (go on) or ``q`` + Enter / end of input
    (stop) on stdin. A helper thread reads stdin, so a Ctrl-C (the stop event) ends the wait as well;
    lines typed while the arm was moving are dropped, so no stray Enter answers a pause ahead."""

    def __init__(self, stop: threading.Event, stdin=None, stream=None) -> None:
        self.stop = stop
        self.stdin = sys.stdin if stdin is None else stdin
        self.stream = sys.stderr if stream is None else stream
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._reader: threading.Thread | None = None

    def __call__(self, prompt: VaryPrompt) -> bool:
        self._drop_typed_ahead()
        self._write(
            f"\n{prompt.text}\nThe arm is at rest. Step out of the workspace, then press Enter to go on, "
            "or type q and Enter to stop (the dataset stays resumable): "
        )
        while True:
            line = self._next_line()
            if line is None:
                self._write("\n")
                return False
            answer = line.strip().lower()
            if answer == "":
                return True
            if answer in STOP_ANSWERS:
                return False
            self._write(f"{answer!r}: press Enter to go on, or type q and Enter to stop: ")

    def _write(self, text: str) -> None:
        self.stream.write(text)
        self.stream.flush()

    def _next_line(self) -> str | None:
        """The next line typed; None at the end of input or once the stop event is set."""
        if self._reader is None:
            self._reader = threading.Thread(target=self._read, name="vary-prompt-stdin", daemon=True)
            self._reader.start()
        while not self.stop.is_set():
            try:
                return self._lines.get(timeout=ANSWER_POLL_S)
            except queue.Empty:
                continue
        return None

    def _drop_typed_ahead(self) -> None:
        while True:
            try:
                if self._lines.get_nowait() is None:  # end of input stays the answer
                    self._lines.put(None)
                    return
            except queue.Empty:
                return

    def _read(self) -> None:
        try:
            for line in iter(self.stdin.readline, ""):
                self._lines.put(line)
        except (OSError, ValueError) as exc:  # stdin closed under us: as the end of input
            log.warning("reading the answer from stdin failed: %s", exc)
        self._lines.put(None)


def vary_profile(args: argparse.Namespace, profile, resumed_every: int | None):
    """The profile with ``--vary-every`` on top (on resume: the run's value unless the flag says the
    same); refused when it needs an operator and stdin is not a terminal."""
    every = args.vary_every
    if every is not None and every < 0:
        raise ConfigError(
            f"--vary-every {every} must be 0 (never pause) or a number of segments between pauses"
        )
    if args.resume:
        run_every = profile.collect.vary_every_segments if resumed_every is None else resumed_every
        if every is not None and every != run_every:
            raise ConfigError(
                f"--vary-every {every} differs from the run's {run_every} (its profile would differ, and a "
                "run resumes only with the settings it was collected with): omit --vary-every on resume"
            )
        every = resumed_every
    if every is not None:
        profile = with_vary_every(profile, every, VARY_REASON)
    pause = profile.collect.vary_every_segments
    if pause > 0 and not _stdin_is_terminal():
        source = (
            f"--vary-every {pause}"
            if args.vary_every is not None
            else f"collect.vary_every_segments = {pause}"
        )
        fix = (
            "resume it from a terminal (the run was collected with these pauses and keeps them)"
            if args.resume
            else "run it from a terminal, or pass --vary-every 0 (on the twin, [randomize] per = "
            '"segment" varies the scene without an operator)'
        )
        raise ConfigError(
            f"{source} pauses the collection every {pause} segments for an operator to vary the "
            f"scene and press Enter, but stdin is not a terminal: {fix}"
        )
    return profile


def _stdin_is_terminal() -> bool:
    try:
        return sys.stdin is not None and sys.stdin.isatty()
    except (AttributeError, ValueError):  # no stdin, or a closed one
        return False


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


def run_twin(args: argparse.Namespace) -> int:
    """``--twin``: the collection's dry run on the twin of the profile (a new run: no resume)."""
    if args.resume or not (args.object and args.family):
        raise ConfigError("collect --twin needs --object and --family (a dry run never resumes a run)")
    if scale_options(args) is not None:
        raise ConfigError("collect --twin dry-runs in one process: leave out --workers / --ray-address")
    if args.samples is not None and args.samples < 1:
        raise ConfigError(f"--samples {args.samples} must be at least 1")
    stop = threading.Event()
    bar = ProgressBar()
    try:
        with sigint_sets(stop):
            dry = dry_run_collect(
                load_profile(args.profile or "sim"), Paths(data_root=Path(args.data_root)), args.object,
                args.family, samples=args.samples, seed=0 if args.seed is None else args.seed, cancel=stop,
                progress=bar, derive=args.derive_region, residual_log=args.residuals_from,
            )  # fmt: skip
    finally:
        bar.done()
    return emit(args, dry.report, dry.text)


def run(args: argparse.Namespace) -> int:
    if args.twin:
        return run_twin(args)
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
    profile = vary_profile(args, load_profile(profile_arg), resumed.vary_every if args.resume else None)
    stop = threading.Event()
    bar = ProgressBar()
    scale = scale_options(args)
    on_vary = TerminalPrompt(stop) if profile.collect.vary_every_segments > 0 and scale is None else None
    try:
        with sigint_sets(stop):
            outcome = collect_dataset(
                profile, Paths(data_root=Path(args.data_root)), object_name, family,
                samples=args.samples, seed=0 if args.seed is None else args.seed, out=args.out,
                resume_dir=args.resume, cancel=stop, progress=bar, profile_arg=profile_arg,
                on_vary=on_vary, derive=args.derive_region, residual_log=args.residuals_from,
                scale=scale, on_scale=bar.workers,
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
    if outcome.region is not None:
        summary["region"] = outcome.region
    if not result.complete:
        again = "" if scale is None else f" --workers {scale.workers or 1}"
        summary["resume"] = f"python -m app collect --resume {folder}{again}"
    human = ("" if outcome.region is None else f"region: {outcome.region}\n") + (
        f"{result.samples}/{n} samples in {folder} ({result.added} new in {result.seconds:.1f} s, "
        f"{result.rate_sps:.1f}/s)" + ("" if result.complete else f"; continue with: {summary['resume']}")
    )
    code = emit(args, summary, human)
    return EXIT_INTERRUPTED if result.stopped and not result.complete else code
