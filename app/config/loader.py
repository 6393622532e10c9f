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


def profile_hash(*paths: Path) -> str:
    """Content hash of the profile file and the files it extends (recorded in datasets and models)."""
    digest = hashlib.sha256()
    for path in paths:
        digest.update(Path(path).read_bytes())
    return digest.hexdigest()[:16]


def load_profile(name_or_path: str | Path = "sim"):
    """A validated profile. A profile may start from another with ``extends = "sim"`` (a name, or a path
    relative to its own file): its tables then change only the keys they name."""
    from app.config.schema import Profile

    path = resolve_profile_path(name_or_path)
    raw, chain = _read_chain(path, [])
    profile = build(Profile, raw, path, prefix="")
    return dataclasses.replace(profile, source_path=str(path), source_hash=profile_hash(*chain))


def _read_chain(path: Path, seen: list[Path]) -> tuple[dict[str, Any], list[Path]]:
    """The TOML of ``path`` merged over the profiles it extends, and the files read (base first)."""
    if path.resolve() in seen:
        cycle = " -> ".join(str(p) for p in [*seen, path.resolve()])
        raise ConfigError(f"{path}: extends makes a cycle ({cycle}); remove one of the extends lines")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc}); fix the syntax at that line") from exc
    base = raw.pop("extends", None)
    if base is None:
        return raw, [path]
    if not isinstance(base, str) or not base:
        raise ConfigError(f'{path}: extends = {base!r} must be a profile name (e.g. "sim") or a .toml path')
    is_path = base.endswith(".toml") or "/" in base
    base_path = resolve_profile_path(path.parent / base if is_path else base)
    base_raw, chain = _read_chain(base_path, [*seen, path.resolve()])
    return _merge(base_raw, raw), [*chain, path]


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        both_tables = isinstance(value, dict) and isinstance(base.get(key), dict)
        out[key] = _merge(base[key], value) if both_tables else value
    return out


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
        if meta.get("rects"):
            _check_rects(value, path, key)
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


def _check_rects(value: list, path: Path, key: str) -> None:
    if len(value) % 4:
        raise ConfigError(
            f"{path}: {key} = {value!r} has {len(value)} numbers: give 4 per rectangle "
            "(x0, y0, x1, y1 as fractions of the image width and height), or [] for none"
        )
    for i in range(0, len(value), 4):
        x0, y0, x1, y1 = value[i : i + 4]
        if not (x0 < x1 and y0 < y1):
            raise ConfigError(
                f"{path}: {key} rectangle {i // 4 + 1} = {value[i : i + 4]!r} is empty: "
                "x0 < x1 and y0 < y1 are needed (fractions, 0 = left/top, 1 = right/bottom)"
            )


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
