"""Grasp success on the twin per object x condition x baseline, next to the paper's table.

    python bench/bench_grasp_success.py [--objects cube] [--conditions bench-near,sim,bench-paper]
        [--baselines blind,coarse,refine,fused] [--n 50] [--yaw-range 0] [--rot] [--seed 0]
        [--models-root models] [--workers N] [--ray-address ADDR]

A condition is a profile (``profiles/bench-*.toml``; ``sim`` is the default trial protocol, the paper's).
Each (object, condition, baseline) is a batch of ``--n`` trials with the object's models of the store
and the demo's recipe (the shipped models'). Trial i draws its start, its placement and its scene from
(seed, i) alone, so every baseline of a condition meets the same placements. ``--workers N`` runs each
batch on N Ray workers, every trial on a fresh twin (the same outcomes at any N, though not those of one
process, where trial i starts where trial i-1 left the arm). Baselines:

- ``blind``: no camera, no model: grasp at the taught P0. It should fail; a condition it passes measures
  the gripper, not vision. A condition counts as informative only where blind grasps <= 30 %.
- ``coarse``: the cone model's approach only; ``refine``: coarse + planar refinement (the method);
  ``fused``: the same with Kalman-fused predictions.

Two measures per batch, each with its Wilson 95 % interval: grasped (lifted, held, centred within the
finger tolerance) and accurate (as the gripper closes, the TCP within ``trials.accuracy_mm`` /
``accuracy_deg`` of the true pre-grasp pose: the paper's accuracy). Prints markdown tables and a JSON
line; the trial logs go to a scratch folder (printed).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from common import PAPER_SUCCESS, bench_profile, machine_line, twin_p0

from app.control.trials.runner import TrialOptions
from app.scale import ScaleOptions
from app.workflows.paths import Paths
from app.workflows.trials import StageFamilies, run_trials

BASELINES = {  # name -> (mode, refine, fusion)
    "blind": ("blind", False, False),
    "coarse": ("vision", False, False),
    "refine": ("vision", True, False),
    "fused": ("vision", True, True),
}
INFORMATIVE_BLIND_RATE = 0.30


def batch(
    obj: str, condition: str, baseline: str, n: int, yaw: float, seed: int, logs: Path, models: str,
    rot: bool, scale: ScaleOptions | None = None,
) -> dict:  # fmt: skip
    profile = bench_profile(obj, profile_name=condition, with_yaw=rot)
    data_root = Path(tempfile.mkdtemp(prefix="bench-p0-"))
    twin_p0(profile, obj, data_root)
    mode, refine, fusion = BASELINES[baseline]
    tag = f"{obj}-{condition}-{baseline}-yaw{yaw:g}" + ("-rot" if rot else "")
    options = TrialOptions(n=n, seed=seed, yaw_range_deg=yaw, fusion=fusion, refine=refine, mode=mode)
    t0 = time.monotonic()
    paths = Paths(data_root, Path(models), logs)
    families = StageFamilies.of(profile.controller)
    log_path = logs / f"{tag}.jsonl"
    s = run_trials(profile, paths, obj, options, families=families, log_path=log_path, scale=scale).summary
    s["wall_s"] = round(time.monotonic() - t0, 1)
    s["tag"] = tag
    print(
        f"{tag}: grasped {s['grasped']}/{s['trials']}, accurate {s['accurate']}/{s['trials']} "
        f"in {s['wall_s']} s; failures {s['failures']}",
        flush=True,
    )
    return s


def rate(s: dict, key: str) -> str:
    value = s[f"{key}_rate"]
    if value is None:
        return "-"
    lo, hi = s["ci95"] if key == "grasped" else s["accurate_ci95"]
    count = s[key]
    return f"{100 * value:.0f} % ({count}/{s['trials']}; {100 * lo:.0f}-{100 * hi:.0f})"


def close_mm(s: dict) -> str:
    v = s["close_position_error"]["median_mm"]
    return "-" if v is None else f"{v:.1f}"


def informative(rows: dict[str, dict]) -> str:
    blind = rows.get("blind")
    if blind is None or blind["grasped_rate"] is None:
        return "unknown (no blind baseline run)"
    share = blind["grasped_rate"]
    verdict = "informative" if share <= INFORMATIVE_BLIND_RATE else "NOT informative: it measures the gripper"
    return f"blind grasps {100 * share:.0f} % -> {verdict} (needs <= {100 * INFORMATIVE_BLIND_RATE:.0f} %)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--objects", default="cube")
    parser.add_argument(
        "--conditions", default="bench-near,sim,bench-paper", help="profiles, comma-separated"
    )
    parser.add_argument("--baselines", default="blind,coarse,refine", help=f"of {', '.join(BASELINES)}")
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--yaw-range", type=float, default=0.0, help="object yaw within +- DEG")
    parser.add_argument("--models-root", default="models")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rot", action="store_true", help="servo with the cone-rot / planar-rot models")
    parser.add_argument("--workers", type=int, default=None, help="Ray workers (default: one process)")
    parser.add_argument("--ray-address", default=None, help="join this Ray cluster (default: a local Ray)")
    args = parser.parse_args()
    scale = ScaleOptions.of(args.workers, args.ray_address)
    baselines = args.baselines.split(",")
    unknown = sorted(set(baselines) - set(BASELINES))
    if unknown:
        parser.error(f"unknown baseline(s) {', '.join(unknown)}: choose among {', '.join(BASELINES)}")
    logs = Path(tempfile.mkdtemp(prefix="bench-trials-"))
    print(f"trial logs in {logs}", flush=True)
    objects, conditions = args.objects.split(","), args.conditions.split(",")
    table = {
        (o, c): {
            b: batch(o, c, b, args.n, args.yaw_range, args.seed, logs, args.models_root, args.rot, scale)
            for b in baselines
        }
        for o in objects
        for c in conditions
    }
    print(machine_line())
    families = "cone-rot + planar-rot" if args.rot else "cone + planar"
    print(f"\nmodels: {args.models_root} ({families}); object yaw +-{args.yaw_range:g} deg; {args.n} a row")
    print("\n| object | condition | baseline | grasped (Wilson 95 %) | accurate (Wilson 95 %) "
          "| close error median mm | paper (real robot) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for (o, c), rows in table.items():
        paper = PAPER_SUCCESS.get(o)
        ref = "-" if paper is None else f"{paper[0 if args.yaw_range == 0 else 1]} %"
        for b, s in rows.items():
            print(
                f"| {o} | {c} | {b} | {rate(s, 'grasped')} | {rate(s, 'accurate')} | {close_mm(s)} | {ref} |"
            )
    print()
    for (o, c), rows in table.items():
        print(f"- {o} on {c}: {informative(rows)}")
    print(json.dumps({f"{o}/{c}": rows for (o, c), rows in table.items()}))


if __name__ == "__main__":
    main()
