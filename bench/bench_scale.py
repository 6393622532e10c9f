"""Twin work on Ray workers: a 2,750-sample cone collection and a 50-trial batch at 1 and 2 workers.

    python bench/bench_scale.py [--samples 2750] [--trials 50] [--object cube] [--repeats 2]
                                [--no-single] [--ray-address ADDR]

Prints, in one run: the time to start Ray (``ray.init`` and the progress board) and to warm two
workers (their first import of the project); then each job at 1 and 2 workers, interleaved
``--repeats`` times, and the ratio of the best times (the machine's load drifts); and, unless
``--no-single``, the job once in one process without Ray (the cost of a fresh twin per shard / trial).
Checks that both worker counts gave the same labels and the same outcomes.
The demo's profile (``bench/common.py``) and the shipped models. Timings depend on the machine's load.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from common import bench_profile, machine_line, twin_p0

from app.control.trials import TrialOptions
from app.dataset import check_dataset, open_dataset
from app.scale import ScaleOptions
from app.scale.engine import Engine, start_worker
from app.workflows.collect import collect_dataset
from app.workflows.paths import Paths
from app.workflows.trials import run_trials


def warm_up(engine: Engine) -> float:
    """Both workers started and the project imported in each (what the first job would pay)."""
    t0 = time.monotonic()

    def load(board, unit):  # the imports a shard and a trial need, then hold the CPU a moment
        start_worker()
        import app.learn.inference
        import app.sim  # noqa: F401

        time.sleep(1.0)
        return unit

    pool = engine.pool(load, "warm-up")
    for unit in range(engine.workers):
        pool.submit(unit)
    while len(pool):
        pool.finished()
    return time.monotonic() - t0 - 1.0


def collection(profile, root: Path, n: int, workers: int | None, tag: str) -> tuple[float, list]:
    out = root / f"collect-{tag}"
    scale = None if workers is None else ScaleOptions(workers)
    t0 = time.monotonic()
    result = collect_dataset(
        profile, Paths(data_root=root), profile.scene.object, "cone", samples=n, out=out, scale=scale,
        derive=False,
    ).result  # fmt: skip
    seconds = time.monotonic() - t0
    assert result.complete and check_dataset(out).ok, f"{out} is incomplete or does not check clean"
    return seconds, open_dataset(out).rows


MODELS = Path(__file__).resolve().parents[1] / "models"  # the shipped ones


def batch(profile, root: Path, n: int, workers: int | None, tag: str) -> tuple[float, list]:
    scale = None if workers is None else ScaleOptions(workers)
    paths = Paths(root, MODELS, root / "trials")
    t0 = time.monotonic()
    log_path = root / f"trials-{tag}.jsonl"
    options = TrialOptions(n=n, seed=0)
    outcome = run_trials(profile, paths, profile.scene.object, options, log_path=log_path, scale=scale)
    keys = [(r.outcome, r.failure_kind, r.placement, r.duration_s) for r in outcome.records]
    return time.monotonic() - t0, keys


def cpu_ticks() -> tuple[int, int]:
    """(idle, total) jiffies of all CPUs so far (/proc/stat): the idle share of a run says whether
    the machine had a core to spare for a second worker."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return fields[3] + fields[4], sum(fields)


def compare(name: str, job, profile, root: Path, size: int, args: argparse.Namespace) -> dict:
    """The job at 1 and 2 workers, interleaved ``--repeats`` times (the machine's load drifts: the best
    time of each is the one least disturbed), then once in one process."""
    times: dict[str, list[float]] = {"1": [], "2": [], "one process": []}
    results = {}
    runs = [1, 2] * args.repeats + ([] if args.no_single else [None])
    for run, workers in enumerate(runs):
        idle0, total0 = cpu_ticks()
        seconds, results[workers] = job(profile, root, size, workers, str(run))
        idle1, total1 = cpu_ticks()
        key = "one process" if workers is None else str(workers)
        times[key].append(round(seconds, 1))
        how = key if workers is None else f"{key} workers"
        idle = 100 * (idle1 - idle0) / max(1, total1 - total0)
        print(f"{name} ({size}), {how}: {seconds:.1f} s (CPUs idle {idle:.0f} %)", flush=True)
    ratio = min(times["1"]) / min(times["2"])
    same = results[1] == results[2]
    print(
        f"{name}: speed-up 2 vs 1 workers {ratio:.2f}x (best of {args.repeats}); identical: {same}",
        flush=True,
    )
    return {"size": size, "seconds": times, "speedup_2_vs_1": round(ratio, 2), "identical": same}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=2750)
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--object", default="cube")
    parser.add_argument("--repeats", type=int, default=2, help="interleaved runs at 1 and 2 workers")
    parser.add_argument("--no-single", action="store_true", help="skip the one-process runs")
    parser.add_argument("--ray-address", default=None)
    args = parser.parse_args()
    profile = bench_profile(args.object)
    root = Path(tempfile.mkdtemp(prefix="bench-scale-"))
    twin_p0(profile, args.object, root)
    print(machine_line(), flush=True)
    t0 = time.monotonic()
    engine = Engine(ScaleOptions(2, args.ray_address))
    startup = time.monotonic() - t0
    warm = warm_up(engine)
    print(f"Ray start {startup:.1f} s (ray.init + board), two workers warm in {warm:.1f} s", flush=True)
    report: dict = {"ray_start_s": round(startup, 2), "warm_up_s": round(warm, 2)}
    for name, job, size in (("collection", collection, args.samples), ("trials", batch, args.trials)):
        report[name] = compare(name, job, profile, root, size, args)
    engine.close()
    print(machine_line())
    print(json.dumps(report))


if __name__ == "__main__":
    main()
