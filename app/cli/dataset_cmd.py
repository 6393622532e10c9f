"""``python -m app dataset check|repair|info DIR [--json]``: inspect and fix a dataset folder."""

from __future__ import annotations

import argparse

from app.cli.output import add_common, emit
from app.dataset import check_dataset, dataset_info, repair_dataset


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("dataset", help="check, repair or describe a dataset folder")
    actions = parser.add_subparsers(dest="dataset_action", metavar="ACTION", required=True)
    for name, func, text in (
        ("check", _check, "read every label and image; exit code 1 when a sample is unusable"),
        ("repair", _repair, "drop unusable samples, a torn last line, orphan images and temp files"),
        ("info", _info, "metadata, counts and label ranges (fast: no image decoding)"),
    ):
        action = actions.add_parser(name, help=text, description=text)
        action.add_argument("dir", help="dataset folder (holds meta.json)")
        add_common(action, profile=False)
        action.set_defaults(func=func)


def _ranges_text(ranges: dict[str, list[float]]) -> list[str]:
    return [f"  {axis:10s} {lo:+.5f} .. {hi:+.5f}" for axis, (lo, hi) in ranges.items()]


def _check(args: argparse.Namespace) -> int:
    report = check_dataset(args.dir)
    lines = [f"{report.dir}: {'OK' if report.ok else 'PROBLEMS'}, {report.samples} samples"]
    lines += [f"problem: {p}" for p in report.problems]
    lines += [f"note: {n}" for n in report.notes]
    if report.label_ranges:
        lines += ["label ranges (min .. max):", *_ranges_text(report.label_ranges)]
    if not report.ok:
        lines.append(f"to drop the unusable samples: python -m app dataset repair {report.dir}")
    return emit(args, report.to_dict(), "\n".join(lines))


def _repair(args: argparse.Namespace) -> int:
    report = repair_dataset(args.dir)
    lines = [f"{report.dir}: {report.samples} samples kept, {len(report.dropped)} item(s) removed"]
    lines += [f"removed: {d}" for d in report.dropped]
    return emit(args, report.to_dict(), "\n".join(lines))


def _info(args: argparse.Namespace) -> int:
    info = dataset_info(args.dir)
    meta = info["meta"]
    requested = info["requested_samples"]
    lines = [
        f"{info['dir']}: {meta['object']} / {meta['family']}, run {meta['run_id']}",
        f"samples {info['samples']} of {requested} requested, {info['segments']} segments, "
        f"{'ended' if info['ended'] else 'not ended (resumable)'}",
        f"profile {meta['profile_name']} (hash {meta['profile_hash']}), storage {meta['storage_size_px']} px",
        f"disk {info['bytes'] / 1e6:.1f} MB, {info['bytes_per_sample']} bytes per sample",
        f"started {meta['start_time']}, ended {meta['end_time']}",
    ]
    if info["label_ranges"]:
        lines += ["label ranges (min .. max):", *_ranges_text(info["label_ranges"])]
    return emit(args, info, "\n".join(lines))
