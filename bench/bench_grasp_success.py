"""Grasp success per object x condition on the twin, and the ablations, next to the paper's table.

    python bench/bench_grasp_success.py [--objects cube] [--n 50] [--conditions 0,30]
                                        [--ablation] [--models-root models] [--seed 0] [--rot]

Each (object, yaw range) cell is a batch of ``--n`` trials (``app.control.trials.runner``)
with the object's models of the store. ``--ablation`` adds, on the same seeds (trial i draws its start
and placement from (seed, i) alone, so every variant sees the same scenes), single-frame vs Kalman-
fused control and coarse-only vs coarse + refine, with the ratios. ``--rot`` servos with the rotation
families (cone-rot, planar-rot: the profile of ``demo --yaw``), so the tool turns to the object.
Prints markdown tables and a JSON line; the trial logs go to a scratch folder (printed).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from common import PAPER_SUCCESS, bench_profile, machine_line, twin_p0

from app.control.trials.runner import TrialOptions
from app.workflows.paths import Paths
from app.workflows.trials import StageFamilies, run_trials

VARIANTS = {  # name -> (fusion, refine)
    "single-frame, coarse+refine": (False, True),
    "fused, coarse+refine": (True, True),
    "single-frame, coarse only": (False, False),
}


def batch(
    obj: str,
    n: int,
    yaw: float,
    fusion: bool,
    refine: bool,
    seed: int,
    logs: Path,
    models: str,
    rot: bool = False,
) -> dict:
    profile = bench_profile(obj, with_yaw=rot)
    data_root = Path(tempfile.mkdtemp(prefix="bench-p0-"))
    twin_p0(profile, obj, data_root)
    tag = f"{obj}-yaw{yaw:g}-{'fused' if fusion else 'single'}-{'refine' if refine else 'coarse'}"
    tag += "-rot" if rot else ""
    options = TrialOptions(n=n, seed=seed, yaw_range_deg=yaw, fusion=fusion, refine=refine)
    t0 = time.monotonic()
    paths = Paths(data_root, Path(models), logs)
    families = StageFamilies.of(profile.controller)
    s = run_trials(profile, paths, obj, options, families=families, log_path=logs / f"{tag}.jsonl").summary
    s["wall_s"] = round(time.monotonic() - t0, 1)
    s["tag"] = tag
    print(f"{tag}: {s['successes']}/{s['trials']} in {s['wall_s']} s; failures {s['failures']}", flush=True)
    return s


def fmt_rate(s: dict) -> str:
    lo, hi = s["ci95"]
    return f"{100 * s['success_rate']:.1f} % ({s['successes']}/{s['trials']}; {100 * lo:.1f}-{100 * hi:.1f})"


def mm(s: dict, stage: str) -> str:
    v = s[f"planar_error_after_{stage}"]["mean_mm"]
    return "-" if v is None else f"{v:.2f}"


def yaw_deg(s: dict) -> str:
    v = (s.get("yaw_error_after_refine") or {}).get("mean_deg")
    return "-" if v is None else f"{v:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--objects", default="cube")
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--conditions", default="0,30", help="yaw ranges in degrees")
    parser.add_argument("--ablation", action="store_true")
    parser.add_argument("--models-root", default="models")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rot", action="store_true", help="servo with the cone-rot / planar-rot models")
    args = parser.parse_args()
    logs = Path(tempfile.mkdtemp(prefix="bench-trials-"))
    print(f"trial logs in {logs}", flush=True)
    objects = args.objects.split(",")
    yaws = [float(c) for c in args.conditions.split(",")]
    table = {
        o: {y: batch(o, args.n, y, False, True, args.seed, logs, args.models_root, args.rot) for y in yaws}
        for o in objects
    }
    print(machine_line())
    print(
        "\n| object | yaw range | models | twin success (Wilson 95 %) | paper (real robot) | coarse mm "
        "| refine mm | refine abs(yaw) deg |"
    )
    print("|---|---|---|---|---|---|---|---|")
    families = "cone-rot + planar-rot" if args.rot else "cone + planar"
    for o in objects:
        for y in yaws:
            paper = PAPER_SUCCESS.get(o)
            ref = "-" if paper is None else f"{paper[0 if y == 0 else 1]} %"
            s = table[o][y]
            print(
                f"| {o} | +-{y:g} deg | {families} | {fmt_rate(s)} | {ref} | {mm(s, 'coarse')} "
                f"| {mm(s, 'refine')} | {yaw_deg(s)} |"
            )
    ablation = {}
    if args.ablation:
        for o in objects:
            base = table[o].get(0.0, None)
            ablation[o] = {
                name: (
                    base
                    if (name.startswith("single-frame, coarse+") and base)
                    else batch(o, args.n, 0.0, f, r, args.seed, logs, args.models_root)
                )
                for name, (f, r) in VARIANTS.items()
            }
        print(
            "\n| object | variant (yaw 0) | success (Wilson 95 %) | coarse mm | refine mm "
            "| ratio to single-frame c+r |"
        )
        print("|---|---|---|---|---|---|")
        for o, rows in ablation.items():
            ref = rows["single-frame, coarse+refine"]["success_rate"] or float("nan")
            for name, s in rows.items():
                ratio = (s["success_rate"] or 0.0) / ref if ref == ref and ref > 0 else float("nan")
                print(
                    f"| {o} | {name} | {fmt_rate(s)} | {mm(s, 'coarse')} | {mm(s, 'refine')} | {ratio:.2f} |"
                )
    print(
        json.dumps(
            {"table": {o: {str(y): s for y, s in r.items()} for o, r in table.items()}, "ablation": ablation}
        )
    )


if __name__ == "__main__":
    main()
