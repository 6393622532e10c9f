"""``python -m app trials``: a headless batch of coarse-to-fine grasp trials.

    python -m app trials --profile P --object NAME --n N [--yaw-range DEG] [--seed S] [--log FILE]
                         [--fusion/--no-fusion] [--no-refine] [--no-failure-sheets] [--json]

Progress goes to stderr, one line per trial. Every trial appends one JSON line to the log (default
TRIALS_DIR/OBJECT/trials.jsonl) before the next starts; a markdown and a CSV summary of the batch are
written next to it, and for each failed trial a contact sheet (PNG) of the frames the controller acted on
with the predicted and the true corrections drawn (LOG_STEM-TRIAL_ID.failure.png). With --json the
summary (trials, successes, success_rate, ci95, planar errors after coarse and after refine, the sheets)
is one JSON object on stdout. Ctrl-C stops after braking the arm. ``--twin`` dry-runs a real profile's
trials on the twin (its saved P0; models from --models-root, or --blind for none): see dry_run.json and
dry_run_paths.png under DATA_ROOT/dry_runs/. ``--workers N`` runs the trials on N Ray workers, each
trial on a new twin (the same outcomes at any N), logged in trial order (``--ray-address ADDR``: a cluster).
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

from app.cli.collect_cmd import EXIT_INTERRUPTED, add_scale_flags, scale_options, sigint_sets
from app.cli.output import add_common, add_twin_flag, emit
from app.config import load_profile
from app.config.schema import Profile
from app.control.trials import TrialOptions, TrialProgress
from app.control.trials.log import summary_markdown
from app.errors import ConfigError
from app.workflows.dry_run_jobs import dry_run_trials
from app.workflows.p0_store import DEFAULT_DATA_ROOT
from app.workflows.paths import Paths
from app.workflows.trials import StageFamilies, run_trials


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
        "--no-failure-sheets", action="store_true",
        help="write no contact sheet (PNG of the acted-on frames, predicted and true corrections) per failed "
        "trial beside the log",
    )  # fmt: skip
    parser.add_argument(
        "--blind", action="store_true",
        help="the baseline that should fail: no camera, no model, grasp at the taught P0 (a condition it "
        "passes measures the gripper, not vision)",
    )  # fmt: skip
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
    add_scale_flags(parser, "run the trials, each on its own twin")
    add_twin_flag(parser)
    parser.set_defaults(func=run)


def _options(args: argparse.Namespace, profile: Profile) -> TrialOptions:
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
        mode="blind" if args.blind else "vision",
        failure_sheets=not args.no_failure_sheets,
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


def run(args: argparse.Namespace) -> int:
    profile = load_profile(args.profile)
    options = _options(args, profile)
    c = profile.controller
    families = StageFamilies(args.coarse_family or c.coarse_family, args.refine_family or c.refine_family)
    log_path = Path(args.log) if args.log else None
    paths = Paths.of(profile, args.data_root, args.models_root)
    cancel = threading.Event()
    scale = scale_options(args)
    if args.twin:
        if scale is not None:
            raise ConfigError("trials --twin dry-runs in one process: leave out --workers / --ray-address")
        with sigint_sets(cancel):
            dry = dry_run_trials(
                profile,
                paths,
                args.object,
                options,
                families=families,
                cancel=cancel,
                progress=_progress_line,
            )
        return emit(args, dry.report, dry.text)
    with sigint_sets(cancel):
        # on the twin a fresh clone has no P0 yet: the workflow teaches it from the object first
        outcome = run_trials(
            profile, paths, args.object, options, families=families, log_path=log_path, cancel=cancel,
            progress=_progress_line, profile_arg=args.profile, scale=scale,
        )  # fmt: skip
    result = {
        "ok": not outcome.cancelled,
        "batch_id": outcome.batch_id,
        **outcome.summary,
        "fusion": options.fusion,
        "refine": options.refine,
        "seed": options.seed,
        "yaw_range_deg": options.yaw_range_deg,
        "log": str(outcome.log_path),
        "summary_md": str(outcome.summary_md),
        "summary_csv": str(outcome.summary_csv),
        "failure_sheets": [str(p) for p in outcome.failure_sheets],
    }
    title = f"trials {outcome.batch_id}: {args.object}, profile {profile.name}"
    code = emit(args, result, summary_markdown(outcome.summary, title))
    return EXIT_INTERRUPTED if outcome.cancelled else code
