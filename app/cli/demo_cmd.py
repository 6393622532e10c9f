"""``python -m app demo``: the whole method on the twin in one command.

    python -m app demo [--quick] [--yaw] [--object cube] [--out DIR] [--install-models] [--json]

Teaches P0 from the object, collects the planar and cone datasets, trains both models, runs a batch of
grasp trials and prints the success table (Wilson 95 %) with the planar errors after coarse and after
refine. ``--yaw`` does the same with the rotation families (planar-rot, cone-rot) and objects placed
with a random yaw, and adds the yaw error after refine. Everything goes to ./runs/demo-<timestamp>/
(or --out); ``models/`` is only written with --install-models. Progress on stderr; with --json one
summary object is the last line on stdout.
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path
from typing import Any

from app.cli.collect_cmd import add_scale_flags, scale_options, sigint_sets
from app.cli.output import add_common, emit
from app.config import load_profile


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="teach, collect, train and run trials on the twin, end to end",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )
    add_common(parser)
    parser.add_argument(
        "--quick", action="store_true", help="smaller datasets, fewer epochs and trials (~3 min)"
    )
    parser.add_argument(
        "--yaw",
        action="store_true",
        help="the rotation families: planar-rot + cone-rot models, objects placed with a random yaw",
    )
    parser.add_argument("--object", default=None, help="scene object (default: the profile's scene.object)")
    parser.add_argument(
        "--out", default=None, metavar="DIR", help="run folder (default ./runs/demo-<timestamp>)"
    )
    parser.add_argument(
        "--install-models", action="store_true", help="copy the trained models into --models-root"
    )
    parser.add_argument("--models-root", default="models", help="where --install-models puts them")
    add_scale_flags(parser, "collect both datasets in shards, each on its own twin")
    parser.set_defaults(profile="bench-paper")  # the paper's protocol in a cell's look: blind fails there
    parser.add_argument("--preset", default=None, help=argparse.SUPPRESS)  # "tiny": the test's size
    parser.add_argument("--trials", type=int, default=None, help=argparse.SUPPRESS)
    parser.set_defaults(func=run)


def _say(text: str) -> None:
    print(f"[demo] {text}", file=sys.stderr, flush=True)


def _human(s: dict[str, Any]) -> str:
    t = s["trials"]
    lo, hi = t["ci95"]
    rate = "-" if t["success_rate"] is None else f"{100 * t['success_rate']:.1f} %"
    coarse, refine = t["planar_error_after_coarse"], t["planar_error_after_refine"]

    def mm(stat: dict[str, Any]) -> str:
        return (
            "-" if stat["mean_mm"] is None else f"{stat['mean_mm']:.2f} mean, {stat['median_mm']:.2f} median"
        )

    def share(summary: dict[str, Any], key: str) -> str:
        value, ci = summary.get(f"{key}_rate"), summary.get("ci95" if key == "grasped" else "accurate_ci95")
        if value is None or ci is None:
            return "-"
        return f"{100 * value:.0f} % ({100 * ci[0]:.0f}-{100 * ci[1]:.0f})"

    b = s.get("blind")
    lines = [
        f"demo ({s['preset']}{', yaw' if s.get('with_yaw') else ''}) on the twin, object {s['object']}, "
        f"{s['wall_s']:.0f} s",
        *(["NOTE: numbers from a quick run (small datasets, few epochs and trials)"] if s["quick"] else []),
        "",
        "| trials | successes | success rate | Wilson 95 % | planar error after coarse (mm) "
        "| after refine (mm) |",
        "|---|---|---|---|---|---|",
        f"| {t['trials']} | {t['successes']} | {rate} | {100 * lo:.1f} - {100 * hi:.1f} % "
        f"| {mm(coarse)} | {mm(refine)} |",
        "",
        "| baseline | grasped (Wilson 95 %) | accurate: TCP within 5 mm / 5 deg at close |",
        "|---|---|---|",
        f"| vision (coarse + refine) | {share(t, 'grasped')} | {share(t, 'accurate')} |",
        *(
            [f"| blind (taught P0, no camera) | {share(b, 'grasped')} | {share(b, 'accurate')} |"]
            if b
            else []
        ),
    ]
    if b and b.get("grasped_rate") is not None:
        verdict = "informative" if b["grasped_rate"] <= 0.3 else "NOT informative: the blind grasp passes it"
        lines.append(f"trial condition: {verdict} (a condition counts where blind grasps <= 30 %)")
    yaw = t.get("yaw_error_after_refine") or {"n": 0}
    if s.get("with_yaw") and yaw["n"]:
        lines.append(
            f"|yaw error| after refine: {yaw['mean_deg']:.2f} deg mean, {yaw['median_deg']:.2f} median "
            f"(objects placed within +- {s['yaw_settings']['trials']['yaw_range_deg']:.0f} deg)"
        )
    if t["failures"]:
        lines.append("failures: " + ", ".join(f"{k} {v}" for k, v in sorted(t["failures"].items())))
    lines += [
        "",
        f"P0:        {s['p0_file']}",
        *(f"dataset:   {d['dir']} ({d['samples']} samples)" for d in s["datasets"].values()),
        *(
            f"model:     {m['dir']} (best epoch {m['best_epoch']}/{m['epochs_run']})"
            for m in s["models"].values()
        ),
        f"trial log: {t['log']} (summary {t['summary_md']})",
        *(f"plot:      {p}" for p in s["plots"].values()),
        *(f"installed: {p}" for p in s["installed_models"]),
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import threading

    from app.errors import ConfigError
    from app.workflows.demo import PRESETS, demo_profile, run_demo

    name = args.preset or ("quick" if args.quick else "default")
    if name not in PRESETS:
        raise ConfigError(f"unknown demo preset {name!r}: choose one of {', '.join(PRESETS)}")
    sizes = PRESETS[name]
    if args.trials is not None:
        sizes = dataclasses.replace(sizes, trials=max(1, args.trials))
    condition = load_profile(args.profile)
    profile = demo_profile(condition, sizes, args.object, with_yaw=args.yaw)
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"demo-{stamp}"
    stop = threading.Event()
    with sigint_sets(stop):
        summary = run_demo(
            profile,
            out,
            sizes,
            _say,
            stop,
            args.models_root if args.install_models else None,
            condition,
            scale_options(args),
        )
    return emit(args, summary, _human(summary))
