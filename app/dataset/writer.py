"""Crash-safe dataset writer.

Every ``append`` first puts the PNG in place (temp name + ``os.replace``), then appends the sample's
label as one line with a single ``write`` on an ``O_APPEND`` descriptor. A ``kill -9`` at any moment
therefore leaves only complete, listed samples, plus at worst an orphan image or a torn last line that
readers ignore and ``resume``/``repair`` remove. Files are fsynced every N samples or T seconds so a
power loss costs at most that much (repair drops whatever did not reach the disk). An exclusive
``flock`` keeps a second writer out; the kernel releases it when the process dies.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from app import __version__
from app.dataset.check import repair_unlocked
from app.dataset.format import (
    IMAGES_DIR,
    LABELS_FILE,
    LOCK_FILE,
    META_FILE,
    TMP_SUFFIX,
    build_label_row,
    complete_meta,
    encode_line,
    fsync_dir,
    read_meta,
    resume_differences,
    utc_now_iso,
    write_file_atomic,
    write_json_atomic,
)
from app.dataset.imageproc import STORAGE_SIZE, encode_png, png_size, to_storage
from app.dataset.reader import parse_labels
from app.errors import DatasetError

log = logging.getLogger(__name__)


class DatasetWriter:
    """Appends samples to one dataset folder. Build it with :meth:`create` or :meth:`resume`."""

    def __init__(
        self,
        dataset_dir: Path,
        meta: dict[str, Any],
        lock_fd: int,
        rows: list[dict[str, Any]],
        sync_every_n: int,
        sync_interval_s: float,
        dropped: list[str],
    ):
        self.dir = Path(dataset_dir)
        self.meta = meta
        self.dropped = dropped  # what resume's repair removed (empty after create)
        self._lock_fd: int | None = lock_fd
        self._count = len(rows)
        self._next_index = max((r["index"] for r in rows), default=-1) + 1
        self._storage_size = tuple(meta["storage_size_px"])
        self._labels_fd = os.open(self.dir / LABELS_FILE, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        fsync_dir(self.dir)
        self._syncer = _Syncer(self.dir, self._labels_fd, sync_every_n, sync_interval_s)

    # ---- construction ------------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        dataset_dir: str | os.PathLike,
        meta: Mapping[str, Any],
        *,
        storage_size: tuple[int, int] = STORAGE_SIZE,
        sync_every_n: int = 50,
        sync_interval_s: float = 1.0,
    ) -> DatasetWriter:
        """Start a new dataset in an empty (or not yet existing) folder.

        ``meta`` must hold :data:`META_REQUIRED`; the writer adds the format version, storage size,
        software version and start time (a caller's ``start_time``/``software_version`` is kept).
        """
        path = Path(dataset_dir)
        full = complete_meta(meta, storage_size, __version__)
        path.mkdir(parents=True, exist_ok=True)
        lock_fd = _lock(path)
        try:
            _refuse_existing(path)
            _remove_temp_files(path)
            (path / IMAGES_DIR).mkdir(exist_ok=True)
            write_json_atomic(path / META_FILE, full)
            writer = cls(path, full, lock_fd, [], sync_every_n, sync_interval_s, [])
        except BaseException:
            os.close(lock_fd)
            raise
        log.info("created dataset %s (%s / %s, run %s)", path, full["object"], full["family"], full["run_id"])
        return writer

    @classmethod
    def resume(
        cls,
        dataset_dir: str | os.PathLike,
        expected: Mapping[str, Any],
        *,
        sync_every_n: int = 50,
        sync_interval_s: float = 1.0,
    ) -> DatasetWriter:
        """Continue a dataset collected with the same settings, after repairing a crash's leftovers.

        Refuses (DatasetError listing every differing key) when profile hash, P0, camera, family or
        object differ from ``expected``; a refused folder is left untouched.
        """
        path = Path(dataset_dir)
        lock_fd = _lock(path)
        try:
            meta = read_meta(path)
            differences = resume_differences(meta, expected)
            if differences:
                raise DatasetError(
                    f"{path} cannot be resumed with these settings ({'; '.join(differences)}); resume "
                    "with the run's original profile, P0 and camera, or start a new run folder"
                )
            report = repair_unlocked(path)
            for line in report.dropped:
                log.warning("%s: resume repaired: %s", path, line)
            rows, _ = parse_labels(path)
            meta["end_time"] = None
            meta.setdefault("resumed_at", []).append(utc_now_iso())
            write_json_atomic(path / META_FILE, meta)
            writer = cls(path, meta, lock_fd, rows, sync_every_n, sync_interval_s, report.dropped)
        except BaseException:
            os.close(lock_fd)
            raise
        log.info("resumed dataset %s at index %d (%d samples)", path, writer.next_index, writer.count)
        return writer

    # ---- writing -----------------------------------------------------------------------------

    @property
    def count(self) -> int:
        """Samples listed in the dataset."""
        return self._count

    @property
    def next_index(self) -> int:
        """The index the next ``append`` gives its sample."""
        return self._next_index

    @property
    def closed(self) -> bool:
        return self._lock_fd is None

    def append(self, image_rgb: np.ndarray, label: Mapping[str, Any]) -> int:
        """Store one sample: the image at the storage size and its label row. Returns its index."""
        if self.closed:
            raise DatasetError(f"{self.dir}: the writer is closed; resume the dataset to add samples")
        row = build_label_row(self._next_index, label)
        return self._store(row, encode_png(to_storage(image_rgb, self._storage_size)))

    def append_png(self, png: bytes, label: Mapping[str, Any]) -> int:
        """Store one sample whose image is already a PNG at the storage size (a shard collected by a
        worker, merged here); the label's ``index`` and ``image`` are the writer's, not the shard's."""
        if self.closed:
            raise DatasetError(f"{self.dir}: the writer is closed; resume the dataset to add samples")
        size = png_size(png)
        if size != self._storage_size:
            raise DatasetError(
                f"{self.dir}: a merged image is {size} px, the dataset stores {self._storage_size}: the "
                "shard was collected with another storage size; collect it again with this dataset's meta"
            )
        fields = {k: v for k, v in label.items() if k not in ("index", "image")}
        return self._store(build_label_row(self._next_index, fields), png)

    def save_meta(self) -> None:
        """Write ``self.meta`` now (atomically), not only at close: for what a resume must find even
        after a kill (a sharded run's shard size)."""
        if not self.closed:
            write_json_atomic(self.dir / META_FILE, self.meta)

    def _store(self, row: dict[str, Any], png: bytes) -> int:
        index = row["index"]
        final = self.dir / row["image"]
        try:
            write_file_atomic(final, png, durable=False)
        except OSError as exc:
            raise DatasetError(
                f"{self.dir}: could not store the image of sample {index} ({exc}); the sample was not "
                "added: free disk space, then append again"
            ) from exc
        self._write_line(encode_line(row), index)
        self._count += 1
        self._next_index += 1
        self._raise_sync_error(self._syncer.add(final))
        return index

    def _write_line(self, line: bytes, index: int) -> None:
        try:
            written = os.write(self._labels_fd, line)  # one write: a crash tears at most this line
            if written != len(line):
                raise OSError(f"short write ({written} of {len(line)} bytes)")
        except OSError as exc:
            self._abandon()  # never glue a later line onto a torn one
            raise DatasetError(
                f"{self.dir}: could not write the label of sample {index} ({exc}); free disk space, "
                f"then resume the dataset (the torn sample is repaired away)"
            ) from exc

    def sync(self) -> None:
        """Block until every sample appended so far is on the disk (the background syncer does this
        every ``sync_every_n`` samples or ``sync_interval_s`` seconds anyway)."""
        if not self.closed:
            self._raise_sync_error(self._syncer.flush())

    def _raise_sync_error(self, error: OSError | None) -> None:
        if error is not None:
            raise DatasetError(
                f"{self.dir}: flushing samples to the disk failed ({error}); the latest samples may not "
                "survive a power loss: check the disk, then resume the dataset"
            ) from error

    def close(self, end: bool = True) -> None:
        """Sync, save ``self.meta`` atomically and release the folder.

        ``end=True`` records the end time (the run is complete); ``end=False`` leaves it unset (paused).
        """
        if self.closed:
            return
        try:
            self._raise_sync_error(self._syncer.stop(flush=True))
            if end:
                self.meta["end_time"] = utc_now_iso()
            write_json_atomic(self.dir / META_FILE, self.meta)
        finally:
            self._abandon()
        log.info("closed dataset %s with %d samples%s", self.dir, self._count, " (ended)" if end else "")

    def _abandon(self) -> None:
        self._syncer.stop(flush=False)  # before the label fd closes: the syncer fsyncs it
        os.close(self._labels_fd)
        if self._lock_fd is not None:
            os.close(self._lock_fd)
        self._lock_fd = None

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        """Leaving a ``with`` block closes without ending: call ``close(end=True)`` when complete."""
        self.close(end=False)

    def __repr__(self) -> str:
        return f"DatasetWriter({str(self.dir)!r}, count={self._count}, next_index={self._next_index})"


# ---- helpers ---------------------------------------------------------------------------------


class _Syncer:
    """fsyncs written images, their folder and the label file in a background thread, so ``append``
    never stalls on the disk (one fsync per image costs milliseconds on slow disks)."""

    def __init__(self, dataset_dir: Path, labels_fd: int, every_n: int, interval_s: float):
        self._images_dir = dataset_dir / IMAGES_DIR
        self._labels_fd = labels_fd
        self._every_n = max(1, int(every_n))
        self._interval_s = min(max(0.01, float(interval_s)), threading.TIMEOUT_MAX)
        self._cond = threading.Condition()
        self._io = threading.Lock()  # one flush at a time: background or sync()
        self._pending: list[Path] = []  # images whose label line is written, not yet fsynced
        self._stopping = False
        self._error: OSError | None = None
        self._thread = threading.Thread(target=self._run, name="dataset-sync", daemon=True)
        self._thread.start()

    def add(self, image_path: Path) -> OSError | None:
        with self._cond:
            self._pending.append(image_path)
            if len(self._pending) >= self._every_n:
                self._cond.notify()
        return self._error

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(
                    lambda: self._stopping or len(self._pending) >= self._every_n, timeout=self._interval_s
                )
                if self._stopping:
                    return
            if self.flush() is not None:
                log.error("dataset sync failed: %s", self._error)
                return

    def flush(self) -> OSError | None:
        with self._io:
            with self._cond:
                batch, self._pending = self._pending, []
            try:
                for path in batch:
                    with contextlib.suppress(FileNotFoundError):
                        fd = os.open(path, os.O_RDONLY)
                        try:
                            os.fsync(fd)
                        finally:
                            os.close(fd)
                if batch:
                    fsync_dir(self._images_dir)
                    os.fsync(self._labels_fd)
            except OSError as exc:
                self._error = exc
        return self._error

    def stop(self, flush: bool) -> OSError | None:
        with self._cond:
            self._stopping = True
            self._cond.notify()
        self._thread.join()
        return self.flush() if flush else self._error


def _lock(path: Path) -> int:
    if not path.is_dir():
        raise DatasetError(f"{path} is not a dataset folder (it does not exist); check the path")
    fd = os.open(path / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise DatasetError(
            f"{path} is being written by another writer (pid {holder}); stop it or use another folder"
        ) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    return fd


def _refuse_existing(path: Path) -> None:
    labels = path / LABELS_FILE
    has_images = any((path / IMAGES_DIR).glob("*.png")) if (path / IMAGES_DIR).is_dir() else False
    if (path / META_FILE).exists() or (labels.exists() and labels.stat().st_size) or has_images:
        raise DatasetError(
            f"{path} already holds a dataset; resume it (DatasetWriter.resume) or pick a new folder"
        )


def _remove_temp_files(path: Path) -> None:
    for tmp in [*path.glob("*" + TMP_SUFFIX), *path.glob(f"{IMAGES_DIR}/*{TMP_SUFFIX}")]:
        tmp.unlink(missing_ok=True)
