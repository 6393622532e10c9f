"""P0 files under the data root (default ``./data``)::

    objects/<object>/p0.json                  the current P0
    objects/<object>/p0-<taught_at>.json      earlier versions, kept when a new P0 is taught

Written atomically (a crash leaves the old file or the new one, never half of one).
"""

from __future__ import annotations

import json
import logging
import os
import re
from datetime import UTC, datetime
from pathlib import Path

from app.control.p0 import P0, check_object_name, p0_from_json
from app.errors import DatasetError

log = logging.getLogger(__name__)

P0_FILE = "p0.json"
DEFAULT_DATA_ROOT = Path("data")


def object_dir(data_root: Path | str, object_name: str) -> Path:
    return Path(data_root) / "objects" / check_object_name(object_name)


def p0_path(data_root: Path | str, object_name: str) -> Path:
    return object_dir(data_root, object_name) / P0_FILE


def save_p0(data_root: Path | str, p0: P0) -> Path:
    """Write ``p0.json`` atomically; an existing one is kept as ``p0-<its taught_at>.json``."""
    path = p0_path(data_root, p0.object_name)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.exists():
        archived = _archive_name(path)
        os.replace(path, archived)
        log.info("previous P0 of %s kept as %s", p0.object_name, archived.name)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(p0.to_json(), indent=2) + "\n")
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    log.info("P0 of %s saved to %s", p0.object_name, path)
    return path


def _archive_name(path: Path) -> Path:
    try:
        stamp = json.loads(path.read_text()).get("taught_at", "")
    except (OSError, ValueError):
        stamp = ""
    if not isinstance(stamp, str) or not stamp:
        stamp = datetime.fromtimestamp(path.stat().st_mtime, UTC).isoformat()
    safe = re.sub(r"[^0-9A-Za-z.]", "", stamp.replace("+00:00", "Z"))
    candidate = path.with_name(f"p0-{safe}.json")
    n = 1
    while candidate.exists():
        candidate = path.with_name(f"p0-{safe}-{n}.json")
        n += 1
    return candidate


def load_p0(data_root: Path | str, object_name: str, profile_arg: str = "sim") -> P0:
    """The current P0 of an object; a clear error naming the teach command if there is none."""
    path = p0_path(data_root, object_name)
    if not path.is_file():
        root = "" if Path(data_root) == DEFAULT_DATA_ROOT else f" --data-root {data_root}"
        raise DatasetError(
            f"no P0 for object {object_name!r} ({path} does not exist): teach it first with "
            f"`python -m app teach --profile {profile_arg} --object {object_name}{root}` "
            f"(on the twin add --from-object)"
        )
    return read_p0_file(path)


def read_p0_file(path: Path) -> P0:
    try:
        raw = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path} is not readable JSON ({exc}): teach P0 again") from exc
    return p0_from_json(raw, str(path))


def list_p0_versions(data_root: Path | str, object_name: str) -> list[Path]:
    """The archived P0 files of an object, oldest first (the current one is not included)."""
    return sorted(object_dir(data_root, object_name).glob("p0-*.json"))
