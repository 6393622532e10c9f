"""Load and validate a profile. Every error names the file, the key, the value and what is allowed."""

from __future__ import annotations

import dataclasses
import hashlib
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

from app.errors import ConfigError

PROFILES_DIR = Path(__file__).resolve().parents[2] / "profiles"


def resolve_profile_path(name_or_path: str | Path) -> Path:
    """A profile name from ``profiles/`` (``sim``) or a path to a TOML file."""
    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or candidate.exists() or "/" in str(name_or_path):
        if not candidate.is_file():
            raise ConfigError(
                f"profile file {candidate} does not exist: give a path to a .toml file "
                f"or a name from {PROFILES_DIR} ({', '.join(available_profiles())})"
            )
        return candidate
    path = PROFILES_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise ConfigError(
            f"no profile named {name_or_path!r} in {PROFILES_DIR}: "
            f"choose one of {', '.join(available_profiles())} or give a path to a .toml file"
        )
    return path


def available_profiles() -> list[str]:
    return sorted(p.stem for p in PROFILES_DIR.glob("*.toml"))


def profile_hash(path: Path) -> str:
    """Content hash of the profile file (recorded in datasets and models)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def load_profile(name_or_path: str | Path = "sim"):
    from app.config.schema import Profile

    path = resolve_profile_path(name_or_path)
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc}); fix the syntax at that line") from exc
    profile = build(Profile, raw, path, prefix="")
    return dataclasses.replace(profile, source_path=str(path), source_hash=profile_hash(path))


def build(cls: type, raw: dict[str, Any], path: Path, prefix: str):
    """Build dataclass ``cls`` from a TOML table, checking keys, types and ranges."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: [{prefix.rstrip('.')}] must be a table, got {raw!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init and not f.name.startswith("source_")}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        key = prefix + unknown[0]
        raise ConfigError(
            f"{path}: unknown key {key!r} (value {raw[unknown[0]]!r}); "
            f"allowed keys here: {', '.join(sorted(fields))}"
        )
    values = {}
    for name, value in raw.items():
        values[name] = _check(hints[name], fields[name], value, path, prefix + name)
    try:
        return cls(**values)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: [{prefix.rstrip('.') or 'top level'}] {exc}") from exc


def _check(hint: Any, f: dataclasses.Field, value: Any, path: Path, key: str) -> Any:
    meta = f.metadata
    if dataclasses.is_dataclass(hint):
        return build(hint, value, path, prefix=key + ".")
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        return _check(args[0], f, value, path, key)
    if origin is tuple:
        item_type = typing.get_args(hint)[0]
        if not isinstance(value, list) or any(not _is_type(v, item_type) for v in value):
            raise ConfigError(f"{path}: {key} = {value!r} must be a list of {item_type.__name__}")
        if "len" in meta and len(value) != meta["len"]:
            raise ConfigError(f"{path}: {key} = {value!r} must have exactly {meta['len']} items")
        for v in value:
            _check_range(v, meta, path, key, value)
        return tuple(item_type(v) for v in value)
    if not _is_type(value, hint):
        raise ConfigError(
            f"{path}: {key} = {value!r} has the wrong type: expected {hint.__name__}, "
            f"got {type(value).__name__}"
        )
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(
            f"{path}: {key} = {value!r} is not allowed: choose one of {', '.join(map(repr, meta['choices']))}"
        )
    _check_range(value, meta, path, key, value)
    return hint(value) if hint is float else value


def _is_type(value: Any, hint: Any) -> bool:
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint)


def _check_range(v: Any, meta: dict, path: Path, key: str, shown: Any) -> None:
    lo, hi = meta.get("min"), meta.get("max")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        lo_s = "-inf" if lo is None else lo
        hi_s = "inf" if hi is None else hi
        raise ConfigError(f"{path}: {key} = {shown!r} is out of range: allowed [{lo_s}, {hi_s}]")
