"""Ray as the engine: start a local Ray (or join a cluster), run units of work with at most N in flight,
cancel them all at once, and read every worker's progress from one board.

Ray is imported here only, when a command asks for workers. A unit whose worker dies (killed, out of
memory, its machine gone) is run again by Ray, from scratch, up to :data:`TASK_RETRIES` times; a cancelled
unit is killed (``ray.cancel(force=True)``) and never retried. Workers hold nothing the driver needs
after their result: the driver alone writes datasets and logs.
"""

from __future__ import annotations

import itertools
import logging
import os
import time
from collections.abc import Callable
from typing import Any

from app.errors import AppError, ConfigError, HardwareError
from app.scale import ScaleOptions

log = logging.getLogger(__name__)

# Workers render offscreen and share the CPUs with each other: one BLAS / torch thread each.
WORKER_ENV = {
    "MUJOCO_GL": "egl",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}
TASK_RETRIES = 3
POLL_S = 0.2  # how often the driver looks at finished units, the board and the cancel event


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--workers / --ray-address need Ray: install it with `.venv/bin/pip install ray==2.61.0` "
            "(scripts/bootstrap.sh does), or run without them in one process"
        ) from None
    return ray


class _Board:
    """The progress board (a Ray actor): per job, each running unit's count and its worker's pid."""

    def __init__(self) -> None:
        self.units: dict[int, dict[int, tuple[int, int]]] = {}

    def report(self, job: int, unit: int, count: int, pid: int) -> None:
        self.units.setdefault(job, {})[unit] = (count, pid)

    def clear(self, job: int) -> None:
        self.units.pop(job, None)

    def snapshot(self, job: int) -> dict[int, tuple[int, int]]:
        return dict(self.units.get(job, {}))


_JOBS = itertools.count(1)
_BOARDS: dict[str, Any] = {}  # Ray job id -> its board: one actor per process's Ray session


def _board(ray: Any) -> Any:
    """This Ray session's board, started once (an actor costs a process start)."""
    session = ray.get_runtime_context().get_job_id()
    if session not in _BOARDS:
        _BOARDS.clear()  # a board of an earlier session is gone with it
        _BOARDS[session] = ray.remote(num_cpus=0)(_Board).remote()
    return _BOARDS[session]


class Engine:
    """One command's use of Ray. Ray and the progress board stay up for the rest of the process (a demo's
    second collection reuses them); the job's rows on the board go at :meth:`close`."""

    def __init__(self, options: ScaleOptions) -> None:
        self.ray = ray = import_ray()
        started = time.monotonic()
        self.started_ray = not ray.is_initialized()
        if self.started_ray:
            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "runtime_env": {"env_vars": WORKER_ENV},
            }
            if not options.address:  # Ray nices its workers to 15: here they are the job, not background
                os.environ.setdefault("RAY_worker_niceness", "0")
            try:
                if options.address:
                    ray.init(address=options.address, **kwargs)
                else:
                    # every core, so a later job of this process may ask for more workers than this one
                    ray.init(num_cpus=max(options.workers or 1, os.cpu_count() or 1), **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = options.address or "a local Ray"
                raise ConfigError(
                    f"could not start or join {where} ({exc}): check --ray-address (the head's "
                    "host:port, `ray start --head` prints it), or leave it out for a local Ray"
                ) from exc
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = options.workers or (max(1, cpus) if options.address else 1)
        self.board = _board(ray)
        self.job = next(_JOBS)
        ray.get(self.board.clear.remote(self.job - 1))  # what an earlier job of this process left
        self.startup_s = time.monotonic() - started
        log.info(
            "Ray %s with %d CPUs: %d workers (%.1f s to start)",
            "joined" if not self.started_ray else "started", cpus, self.workers, self.startup_s,
        )  # fmt: skip

    def pool(self, fn: Callable[..., Any], what: str) -> TaskPool:
        """Units of ``fn(*args, board, unit)`` on the workers, one CPU each (``board`` for
        :func:`report`); ``what`` names them."""
        remote = self.ray.remote(num_cpus=1, max_retries=TASK_RETRIES)(fn)
        return TaskPool(self, remote, what)

    def progress(self) -> dict[int, tuple[int, int]]:
        """Each running unit's (count, worker pid), as its worker last reported it."""
        return self.ray.get(self.board.snapshot.remote(self.job))

    def close(self) -> None:
        self.board.clear.remote(self.job)


class TaskPool:
    """Submitted units by id; :meth:`finished` hands over the ones done, in no particular order."""

    def __init__(self, engine: Engine, remote: Any, what: str) -> None:
        self.engine, self.remote, self.what = engine, remote, what
        self.running: dict[Any, int] = {}  # object ref -> unit

    def __len__(self) -> int:
        return len(self.running)

    def submit(self, unit: int, *args: Any) -> None:
        ref = self.remote.remote(*args, (self.engine.board, self.engine.job), unit)
        self.running[ref] = unit

    def finished(self, timeout_s: float = POLL_S) -> list[tuple[int, Any]]:
        """The units that finished within ``timeout_s``, with their results; a unit's error is raised
        as the worker raised it (an AppError), after the other units are cancelled."""
        if not self.running:
            time.sleep(timeout_s)
            return []
        ray = self.engine.ray
        ready, _ = ray.wait(list(self.running), num_returns=len(self.running), timeout=timeout_s)
        out = []
        for ref in ready:
            unit = self.running.pop(ref)
            try:
                out.append((unit, self._get(ref, unit)))
            except BaseException:
                self.cancel()
                raise
        return out

    def _get(self, ref: Any, unit: int) -> Any:
        ray = self.engine.ray
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as exc:
            if isinstance(exc.cause, AppError):
                raise exc.cause from None  # the worker's own error, worded as one process words it
            raise AppError(f"{self.what} {unit} failed on its worker: {exc.cause!r}") from exc
        except ray.exceptions.RayError as exc:
            raise HardwareError(
                f"{self.what} {unit}: its worker died {TASK_RETRIES + 1} times ({type(exc).__name__}); "
                "check the workers' memory and logs (/tmp/ray/session_latest/logs), then run it again"
            ) from exc

    def cancel(self, force: bool = True) -> None:
        """End every running unit now, nothing it holds is kept: ``force`` kills its worker process, else the
        unit is interrupted and the worker stays. Callers force: an interrupt that lands in a worker's
        first ``import torch`` leaves a process that can never import it again."""
        for ref in self.running:
            self.engine.ray.cancel(ref, force=force)
        self.running.clear()


def report(board: tuple[Any, int], unit: int, count: int) -> None:
    """A worker's progress on its unit (``board``: the board and the job), fire and forget."""
    actor, job = board
    actor.report.remote(job, unit, int(count), os.getpid())


def start_worker() -> None:
    """What every unit does first in its worker: the environment a twin and torch need there."""
    for key, value in WORKER_ENV.items():
        os.environ.setdefault(key, value)
    import torch

    torch.set_num_threads(1)
