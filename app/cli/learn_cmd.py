"""``python -m app train`` and ``python -m app eval``: the pose-correction network from the shell.

    train --dataset DIR [DIR ...] [--epochs N] [--input-size 64] [--arch paper|paper+coordconv|...]
          [--rotation-loss-weight W]
          [--out MODEL_DIR | --object NAME --family F] [--seed S] [--resume] [--json]
    eval  --model MODEL_DIR --dataset DIR [DIR ...] [--record] [--json]
    eval  --table [--models-root models] [--json]
    calibrate --model MODEL_DIR | --object NAME --family F  [--json]

Training settings start from the profile's [train] section with its [family_train.<family>] keys for
the datasets' family on top; flags override both. Progress goes to
stderr (logging); with --json the result is one JSON object, the last line on stdout.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.cli.output import add_common, emit
from app.errors import ConfigError
from app.workflows.evaluate import evaluate, model_dir_of, store_table
from app.workflows.paths import Paths
from app.workflows.train import train

# flag -> TrainConfig field
_OVERRIDES = {
    "epochs": "epochs",
    "input_size": "input_size_px",
    "arch": "arch",
    "seed": "seed",
    "batch_size": "batch_size",
    "lr": "lr",
    "device": "device",
    "threads": "cpu_threads",
    "rotation_loss_weight": "rotation_loss_weight",
}


def register(subparsers: argparse._SubParsersAction) -> None:
    train = subparsers.add_parser("train", help="train a pose-correction model on datasets")
    train.add_argument("--dataset", nargs="+", required=True, metavar="DIR", help="dataset folder(s)")
    train.add_argument("--epochs", type=int, help="upper bound on epochs (early stopping may end sooner)")
    train.add_argument("--input-size", type=int, help="network input side in px (64 or 128)")
    train.add_argument("--arch", help="'paper' or 'paper+coordconv', '+bn', '+rot6d', '+yaw' combinations")
    train.add_argument("--seed", type=int)
    train.add_argument("--batch-size", type=int)
    train.add_argument("--lr", type=float, help="Adam learning rate")
    train.add_argument("--device", choices=("auto", "cpu", "cuda"))
    train.add_argument("--threads", type=int, help="torch CPU threads (fix it to reproduce a run)")
    train.add_argument(
        "--rotation-loss-weight", type=float, help="loss = MSE(t, m) + W * MSE(rotation); the paper's 0.01"
    )
    _add_model_location(train, out_flag=True)
    train.add_argument("--resume", action="store_true", help="continue the run from its checkpoint")
    add_common(train, profile=True)
    train.set_defaults(func=_train)

    ev = subparsers.add_parser("eval", help="evaluate a model on datasets, or print the results table")
    ev.add_argument("--model", metavar="MODEL_DIR", help="model folder (holds model.json)")
    ev.add_argument("--dataset", nargs="+", metavar="DIR", help="dataset folder(s) to evaluate on")
    ev.add_argument("--table", action="store_true", help="objects x families table of the model store")
    ev.add_argument("--record", action="store_true", help="append the result to the model's metadata")
    _add_model_location(ev, out_flag=False)
    add_common(ev, profile=False)
    ev.set_defaults(func=_eval)

    cal = subparsers.add_parser(
        "calibrate", help="fit a model's output calibration on its validation split (models made before it)"
    )
    cal.add_argument("--model", metavar="MODEL_DIR", help="model folder (holds model.json)")
    _add_model_location(cal, out_flag=False)
    add_common(cal, profile=False)
    cal.set_defaults(func=_calibrate)


def _add_model_location(parser: argparse.ArgumentParser, out_flag: bool) -> None:
    if out_flag:
        parser.add_argument("--out", metavar="MODEL_DIR", help="model folder (default: the store's)")
    parser.add_argument("--object", help="object name: the model goes to MODELS_ROOT/OBJECT/FAMILY")
    parser.add_argument("--family", help="data family name (with --object)")
    parser.add_argument("--models-root", default="models", help="model store root (default: models)")


def _train(args: argparse.Namespace) -> int:
    from app.config.loader import load_profile

    profile = load_profile(args.profile)
    overrides = {
        field: getattr(args, flag) for flag, field in _OVERRIDES.items() if getattr(args, flag) is not None
    }
    outcome = train(
        profile, Paths(models_root=Path(args.models_root)), args.dataset, object_name=args.object,
        family=args.family, out=args.out, overrides=overrides, resume=args.resume,
    )  # fmt: skip
    result, folder = outcome.result, outcome.model_dir
    summary = {"ok": True, **result.summary()}
    m = result.val_metrics
    human = (
        f"model {folder} ({result.spec.name}, {result.spec.input_size_px} px): best epoch "
        f"{result.best_epoch} of {result.epochs_run} ({result.stopped_reason})\n"
        + _metrics_text(m, "validation")
    )
    return emit(args, summary, human)


def _calibrate(args: argparse.Namespace) -> int:
    from app.learn.recalibrate import recalibrate

    if bool(args.model) == bool(args.object and args.family):
        raise ConfigError("calibrate needs --model MODEL_DIR or --object NAME --family F (one of them)")
    folder = Path(args.model) if args.model else Path(args.models_root) / args.object / args.family
    record = recalibrate(folder)
    fit = record["fit"]
    skipped = "".join(f"\n  {axis} left alone: {why}" for axis, why in fit["skipped"].items())
    human = (
        f"model {folder}: translation gain {', '.join(f'{g:.3f}' for g in fit['t_gain'])}, offset "
        f"{', '.join(f'{1e3 * o:+.2f}' for o in fit['t_offset_m'])} mm; yaw gain {fit['yaw_gain']:.3f}"
        + skipped
    )
    return emit(args, {"ok": True, "model_dir": str(folder), **record}, human)


def _metrics_text(m: dict[str, Any], what: str) -> str:
    t, r = m["translation_error_m"], m["rotation_error_rad"]
    return (
        f"{what}: {m['samples']} samples, accuracy {m['accuracy']:.3f} (t < 5 mm and r < 0.087 rad)\n"
        f"  translation error m   mean {t['mean']:.4f}  median {t['median']:.4f}  p90 {t['p90']:.4f}\n"
        f"  rotation error rad    mean {r['mean']:.4f}  median {r['median']:.4f}  p90 {r['p90']:.4f}"
    )


def _eval(args: argparse.Namespace) -> int:
    from app.learn.evaluate import format_table

    paths = Paths(models_root=Path(args.models_root))
    if args.table:
        table = store_table(paths)
        return emit(args, {"ok": True, **table}, format_table(table))
    if not args.dataset:
        raise ConfigError("eval needs --dataset DIR [DIR ...] (or --table for the model store's table)")
    model_dir = model_dir_of(paths, args.model, args.object, args.family)
    report = evaluate(model_dir, args.dataset, record=args.record)
    human = f"model {model_dir} on {', '.join(args.dataset)}\n" + _metrics_text(report, "evaluation")
    if report["includes_training_data"]:
        human += "\nnote: this is the model's training data; evaluate on a held-out run for honest numbers"
    return emit(args, {"ok": True, **report}, human)
