"""Twin work beyond one process: collection shards, trial batches and evaluations on Ray workers.

Nothing here imports Ray at import time: the single-process commands never load it. A command given
``--workers N`` or ``--ray-address ADDR`` builds a :class:`ScaleOptions` and the engine
(:mod:`app.scale.engine`) starts a local Ray (or joins the cluster) on first use. Each worker builds its
own twin per unit of work, so a unit's result is a function of (profile, seed, unit index) only:

- a collection shard (:mod:`app.scale.collect_shards`): ``shard_segments`` consecutive segments of
  the run, collected on a fresh twin; the driver merges shards in order into one dataset;
- a trial (:mod:`app.scale.trial_batches`): trial i on a fresh twin, drawn from (seed, i); the driver
  writes the log in trial order.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.errors import ConfigError

SHARD_SEGMENTS = 12  # segments per shard: ~110 samples of the demo cone, 1.3-2 s of work (0.3 s a new twin)


@dataclass(frozen=True)
class ScaleOptions:
    """How many workers, and where (``address`` None: a local Ray on this machine)."""

    workers: int | None = None  # None: one per CPU of the cluster joined (a local Ray: 1)
    address: str | None = None
    shard_segments: int = SHARD_SEGMENTS  # a new collection's shard size (a resumed one keeps its own)

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"--workers {self.workers} must be at least 1")
        if self.shard_segments < 1:
            raise ConfigError(f"shard_segments {self.shard_segments} must be at least 1")

    @classmethod
    def of(
        cls, workers: int | None, address: str | None, shard_segments: int | None = None
    ) -> ScaleOptions | None:
        """The options the flags ask for; None (one process, no Ray) when neither is given."""
        if workers is None and not address:
            return None
        return cls(workers, address or None, SHARD_SEGMENTS if shard_segments is None else shard_segments)


@dataclass(frozen=True)
class ScaleProgress:
    """The workers' view of a job (what the TUI's job view shows beside the job's own progress)."""

    what: str  # the unit: "collection shard" or "trial"
    workers: int
    done: int  # units merged into the dataset / written to the log
    running: dict[int, tuple[int, int]]  # unit -> (its samples or stages so far, its worker's pid)
    total: int | None  # units in the job (trials: n; shards: None, the driver stops at n samples)
    startup_s: float  # starting or joining Ray, and the progress board

    @property
    def text(self) -> str:
        units = ", ".join(f"#{u} {c}" for u, (c, _) in sorted(self.running.items()))
        total = "" if self.total is None else f"/{self.total}"
        running = f"{len(self.running)} running on {self.workers} workers"
        return f"{self.done}{total} {self.what}s done, {running}" + (f" ({units})" if units else "")
