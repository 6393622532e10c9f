"""Collections and trial batches on a real local Ray (two CPUs): the same dataset and the same trial
outcomes at one and two workers, a killed worker's shard redone, a stop that ends every worker and
leaves a dataset that checks clean and resumes to the same samples."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
from c2f_fixtures import cli, teach_cube
from c2f_fixtures import write_profile as write_trials_profile
from helpers_collect_kill import teach, write_profile
from test_trials_cli import PROFILE as TRIALS_PROFILE
from test_trials_cli import save_untrained

from app.config import load_profile
from app.control.trials import TrialOptions
from app.control.trials.log import read_trial_records
from app.dataset import check_dataset, open_dataset
from app.scale import ScaleOptions
from app.workflows.collect import collect_dataset
from app.workflows.paths import Paths
from app.workflows.trials import run_trials

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]  # one local Ray: the module on one worker
REPO = Path(__file__).resolve().parents[1]
SAMPLES = 200
SHARD = 3  # segments per shard: ~50 samples of the small cone, four shards for SAMPLES


@pytest.fixture(scope="module")
def local_ray():
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def cell_profile(tmp_path_factory):
    root = tmp_path_factory.mktemp("scale_collect")
    path = write_profile(root)
    teach(path, root)
    return root, path


def collect_argv(root: Path, profile: Path, out: Path, workers: int) -> list[str]:
    return ["collect", "--profile", str(profile), "--object", "cube", "--family", "cone", "--samples",
            str(SAMPLES), "--out", str(out), "--data-root", str(root), "--workers", str(workers),
            "--shard-segments", str(SHARD), "--json"]  # fmt: skip


def samples_of(folder: Path) -> list[tuple[dict, bytes]]:
    ds = open_dataset(folder)
    return [(row, (folder / row["image"]).read_bytes()) for row in ds.rows]


@pytest.fixture(scope="module")
def reference(local_ray, cell_profile):
    """The dataset collected by one worker (the CLI)."""
    root, profile = cell_profile
    code, out = cli(collect_argv(root, profile, root / "one", 1))
    assert code == 0, out
    return samples_of(root / "one")


def test_two_workers_collect_the_same_dataset_as_one(reference, cell_profile):
    root, profile = cell_profile
    code, out = cli(collect_argv(root, profile, root / "two", 2))
    assert code == 0, out
    assert check_dataset(root / "two").ok
    assert [row["index"] for row, _ in reference] == list(range(SAMPLES))  # contiguous sample ids
    assert len({row["segment"] // SHARD for row, _ in reference}) >= 3  # several shards were merged
    assert samples_of(root / "two") == reference  # every label and every image byte
    assert open_dataset(root / "two").meta["shards"] == {"segments": SHARD}


def test_a_killed_worker_has_its_shard_redone(reference, cell_profile):
    root, profile = cell_profile
    killed: list[int] = []

    def kill_one(p):  # a worker deep into its shard, once
        busy = [pid for count, pid in p.running.values() if count >= 15]
        if busy and not killed:
            os.kill(busy[0], signal.SIGKILL)
            killed.append(busy[0])

    out = root / "killed"
    outcome = collect_dataset(
        load_profile(profile), Paths(data_root=root), "cube", "cone", samples=SAMPLES, out=out,
        scale=ScaleOptions(2, None, SHARD), on_scale=kill_one,
    )  # fmt: skip
    assert killed and outcome.result.complete
    assert check_dataset(out).ok and not check_dataset(out).notes
    assert samples_of(out) == reference


def test_stop_ends_every_worker_and_the_run_resumes_to_the_same_dataset(reference, cell_profile):
    root, profile = cell_profile
    stop, pids = threading.Event(), set()

    def on_progress(p):
        if p.samples >= 60:
            stop.set()

    out = root / "stopped"
    outcome = collect_dataset(
        load_profile(profile), Paths(data_root=root), "cube", "cone", samples=SAMPLES, out=out,
        scale=ScaleOptions(2, None, SHARD), cancel=stop, progress=on_progress,
        on_scale=lambda p: stop.is_set() and pids.update(pid for _, pid in p.running.values()),
    )  # fmt: skip
    result = outcome.result
    assert result.stopped and not result.complete and result.samples < SAMPLES
    assert check_dataset(out).ok
    assert samples_of(out) == reference[: result.samples]  # whole shards (and a merged prefix) only
    # the workers of the shards running at the stop were killed (none is named when the stop came
    # before the next progress report, 0.2 s)
    assert _all_gone(pids)

    code, text = cli(["collect", "--resume", str(out), "--data-root", str(root), "--json"])
    assert code == 2 and "--workers" in text  # a run collected in shards resumes only in shards
    code, text = cli(["collect", "--resume", str(out), "--data-root", str(root), "--workers", "2", "--json"])
    assert code == 0, text
    assert samples_of(out) == reference


def _all_gone(pids: set[int], within_s: float = 10.0) -> bool:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        alive = [pid for pid in pids if _alive(pid)]
        if not alive:
            return True
        time.sleep(0.2)
    return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie waiting for its parent is gone as a worker
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


@pytest.fixture(scope="module")
def trials_setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("scale_trials")
    profile = write_trials_profile(root, TRIALS_PROFILE)
    teach_cube(profile, root / "data", "--json")
    save_untrained(root / "models", "cone", (0.0, 0.0, 0.03))
    save_untrained(root / "models", "planar", (0.0, 0.0, 0.0))
    return root, profile


def run_batch(root: Path, profile: Path, log: Path, workers: int) -> list:
    argv = ["trials", "--profile", str(profile), "--object", "cube", "--n", "4", "--seed", "5", "--log",
            str(log), "--data-root", str(root / "data"), "--models-root", str(root / "models"),
            "--workers", str(workers), "--json"]  # fmt: skip
    code, out = cli(argv)
    assert code == 0, out
    return read_trial_records(log)


def outcome_of(r) -> tuple:
    stages = [(s.name, s.planar_error_m) for s in r.stages]
    return (r.index, r.outcome, r.failure_kind, r.placement, r.pregrasp_pose_in_base, r.duration_s, stages)


def test_trial_outcomes_are_the_same_at_one_and_two_workers(local_ray, trials_setup):
    root, profile = trials_setup
    one = run_batch(root, profile, root / "one.jsonl", 1)
    two = run_batch(root, profile, root / "two.jsonl", 2)
    assert [r.index for r in two] == [0, 1, 2, 3]  # the driver wrote them in trial order
    assert [outcome_of(r) for r in one] == [outcome_of(r) for r in two]


def test_a_stopped_batch_logs_the_trials_before_the_first_unfinished_one(local_ray, trials_setup):
    root, profile = trials_setup
    stop, pids = threading.Event(), set()
    prof = load_profile(profile)
    paths = Paths(root / "data", root / "models", root / "trials")
    options = TrialOptions(n=6, seed=5)
    outcome = run_trials(
        prof, paths, "cube", options, log_path=root / "stopped.jsonl", cancel=stop,
        progress=lambda p: stop.set(), scale=ScaleOptions(2),
        on_scale=lambda p: stop.is_set() and pids.update(pid for _, pid in p.running.values()),
    )  # fmt: skip
    logged = [r.index for r in read_trial_records(root / "stopped.jsonl")]
    assert outcome.cancelled and 1 <= len(logged) < 6
    assert logged == list(range(len(logged)))  # a prefix, in order
    # the workers of the trials running at the stop were killed (none is named when the stop came
    # before the next progress report, 0.2 s)
    assert _all_gone(pids)


def test_one_process_commands_never_import_ray():
    code = (
        "import sys, app.cli, app.workflows.collect, app.workflows.trials, app.scale.collect_shards, "
        "app.scale.trial_batches; assert 'ray' not in sys.modules, 'ray was imported'"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


def test_the_tui_collects_on_workers_and_shows_them_in_the_job_view(local_ray, cell_profile):
    """The Collect pane's workers field: the job runs on Ray workers, its progress line names them, and
    the dataset checks clean."""
    import asyncio

    from helpers_tui import running_app, wait_for, wait_job, widget_text
    from textual.widgets import Input, Select

    from app.ui.session import Session

    root, profile_path = cell_profile
    session = Session(
        load_profile(profile_path), data_root=root, models_root=root / "models", trials_root=root / "trials"
    )
    seen: list[str] = []

    async def run() -> None:
        async with running_app(session) as (app, pilot):
            await pilot.press("3")
            app.query_one("#collect-family", Select).value = "cone"
            app.query_one("#collect-samples", Input).value = str(SAMPLES)
            app.query_one("#collect-workers", Input).value = "2"
            await pilot.pause(0.2)
            await pilot.press("n")

            def workers_shown() -> bool:
                text = widget_text(app, "#collect-rate")
                seen.append(text)
                return "on 2 workers" in text

            await wait_for(pilot, workers_shown, 120, "the workers in the job view")
            job = await wait_job(pilot, session, "collect", 180)
            assert job.status == "done", job.error
            report = check_dataset(job.result.dir)
            assert report.ok and report.samples == SAMPLES, report.problems

            # the stop key cancels every worker; what was merged stays a valid, resumable dataset
            seen.clear()
            await pilot.press("n")
            await wait_for(pilot, workers_shown, 120, "the workers of the second run")
            await pilot.press("space")
            job = await wait_job(pilot, session, "collect", 60)
            assert job.status == "stopped", job.error
            report = check_dataset(job.result.dir)
            assert report.ok and report.samples < SAMPLES, report.problems

    asyncio.run(run())
    assert any("shards done" in text for text in seen)
