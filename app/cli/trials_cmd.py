"""``python -m app trials``: a headless batch of coarse-to-fine grasp trials.

    python -m app trials --profile P --object NAME --n N [--yaw-range DEG] [--seed S] [--log FILE]
                         [--fusion/--no-fusion] [--no-refine] [--json]

Progress goes to stderr, one line per trial. Every trial appends one JSON line to the log (default
TRIALS_DIR/OBJECT/trials.jsonl) before the next starts; a markdown and a CSV summary of the batch are
written next to it. With --json the summary (trials, successes, success_rate, ci95, planar errors
after coarse and after refine) is one JSON object on stdout. Ctrl-C stops after braking the arm.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import threading
from pathlib import Path
from typing import Any

from app.cell_factory import profile_for_object
from app.cli.collect_cmd import EXIT_INTERRUPTED, build_cell, sigint_sets
from app.cli.output import add_common, emit
from app.config import load_profile
from app.control.grasping.models import load_stage_model
from app.control.trials.log import TrialLog, read_trial_log, records_csv, summarise, summary_markdown
from app.control.trials.runner import TrialOptions, TrialProgress, TrialRunner
from app.demo import ensure_twin_p0
from app.errors import ConfigError
from app.workflows.dataset_runs import render_size_px
from app.workflows.p0_store import DEFAULT_DATA_ROOT


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "trials", help="run a batch of coarse-to-fine grasp trials", description=__doc__.split("\n\n")[0]
    )
    add_common(parser)
    parser.add_argument("--object", required=True, help="object name (P0 taught, models trained)")
    parser.add_argument("--n", type=int, default=10, help="number of trials (default 10)")
    parser.add_argument(
        "--yaw-range", type=float, default=None, metavar="DEG",
        help="twin: random object yaw within +- DEG (default trials.yaw_range_deg)",
    )  # fmt: skip
    parser.add_argument("--seed", type=int, default=None, help="batch seed (default trials.seed)")
    parser.add_argument("--log", default=None, metavar="FILE", help="trial log (JSON lines, appended)")
    parser.add_argument(
        "--fusion", action=argparse.BooleanOptionalAction, default=None,
        help="Kalman-fuse predictions over frames (default controller.fusion)",
    )  # fmt: skip
    parser.add_argument("--no-refine", action="store_true", help="grasp straight after the coarse approach")
    parser.add_argument(
        "--coarse-family", choices=("cone", "cone-rot"), default=None,
        help="model family of the approach (default controller.coarse_family)",
    )  # fmt: skip
    parser.add_argument(
        "--refine-family", choices=("planar", "planar-rot"), default=None,
        help="model family of the refinement (default controller.refine_family)",
    )  # fmt: skip
    parser.add_argument("--data-root", default=str(DEFAULT_DATA_ROOT), help="data folder (default ./data)")
    parser.add_argument("--models-root", default="models", help="model store root (default ./models)")
    parser.set_defaults(func=run)


def _profile(args: argparse.Namespace) -> Any:
    profile = profile_for_object(load_profile(args.profile), args.object)  # the twin shows that object
    c = profile.controller
    changes = {
        k: v for k, v in (("coarse_family", args.coarse_family), ("refine_family", args.refine_family)) if v
    }
    if changes:
        profile = dataclasses.replace(profile, controller=dataclasses.replace(c, **changes))
    return profile


def _options(args: argparse.Namespace, profile: Any) -> TrialOptions:
    if args.n < 1:
        raise ConfigError(f"--n {args.n} must be at least 1")
    yaw = profile.trials.yaw_range_deg if args.yaw_range is None else args.yaw_range
    if not 0.0 <= yaw <= 180.0:
        raise ConfigError(f"--yaw-range {yaw} must lie within 0..180 degrees")
    return TrialOptions(
        n=args.n,
        seed=profile.trials.seed if args.seed is None else args.seed,
        yaw_range_deg=float(yaw),
        fusion=profile.controller.fusion if args.fusion is None else bool(args.fusion),
        refine=not args.no_refine,
    )


def _progress_line(p: TrialProgress) -> None:
    errors = ", ".join(
        f"{stage} {'-' if e is None else f'{e * 1e3:.1f} mm'}" for stage, e in p.planar_error_m.items()
    )
    why = f" ({p.failure_kind})" if p.failure_kind else ""
    print(
        f"trial {p.index + 1}/{p.n}: {p.outcome}{why}; planar error {errors or '-'}; "
        f"{p.successes}/{p.index + 1} succeeded",
        file=sys.stderr, flush=True,
    )  # fmt: skip


def summary_paths(log_path: Path, batch_id: str) -> tuple[Path, Path]:
    stem = log_path.name.removesuffix(".jsonl")
    return (
        log_path.with_name(f"{stem}-{batch_id}.summary.md"),
        log_path.with_name(f"{stem}-{batch_id}.summary.csv"),
    )


def run(args: argparse.Namespace) -> int:
    from app.dataset.format import write_file_atomic
    from app.learn.store import ModelStore

    profile = _profile(args)
    options = _options(args, profile)
    # On the twin a fresh clone has no P0 yet: teach it from the object (the shipped models' P0).
    p0 = ensure_twin_p0(profile, args.data_root, args.object, profile_arg=args.profile)
    store = ModelStore(args.models_root)
    cfg = profile.controller
    coarse = load_stage_model(store, args.object, cfg.coarse_family, cfg)
    refine = None if args.no_refine else load_stage_model(store, args.object, cfg.refine_family, cfg)
    log_path = Path(args.log) if args.log else Path(profile.trials.log_dir) / args.object / "trials.jsonl"
    cancel = threading.Event()
    with TrialLog(log_path) as trial_log:
        cell = build_cell(profile, image_size_px=render_size_px(profile))
        try:
            runner = TrialRunner(cell, profile, p0, coarse, refine, trial_log, cancel_event=cancel)
            with sigint_sets(cancel):
                batch = runner.run(options, _progress_line)
        finally:
            cell.close()
    # the summary is recomputed from the log itself: what --json says is what the file holds
    records = read_trial_log(log_path, batch_id=options.batch_id)
    summary = summarise(records)
    md_path, csv_path = summary_paths(log_path, options.batch_id)
    title = f"trials {options.batch_id}: {args.object}, profile {profile.name}"
    write_file_atomic(md_path, summary_markdown(summary, title).encode())
    write_file_atomic(csv_path, records_csv(records).encode())
    result = {
        "ok": not batch.cancelled,
        "batch_id": options.batch_id,
        **summary,
        "fusion": options.fusion,
        "refine": options.refine,
        "seed": options.seed,
        "yaw_range_deg": options.yaw_range_deg,
        "log": str(log_path),
        "summary_md": str(md_path),
        "summary_csv": str(csv_path),
    }
    code = emit(args, result, summary_markdown(summary, title))
    return EXIT_INTERRUPTED if batch.cancelled else code
