"""Load and validate a profile. Every error names the file, the key, the value and what is allowed.

``Profile.with_overrides`` (``apply_overrides`` here) puts values from code on a loaded profile through
the same checks, and records them in its provenance; ``profile_tables`` reads one file's own tables as
such a layer (the demo's recipe).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import tomllib
import types
import typing
from collections.abc import Mapping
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


def profile_tables(name_or_path: str | Path) -> dict[str, dict[str, Any]]:
    """The tables a profile file sets itself (not those of the profiles it extends, nor its top-level
    ``name``, ``description``, ``kind``, ``extends``), as dotted sections: ``{"collect.planar":
    {"side_m": 0.05}}``, the form ``Profile.with_overrides`` takes. The file is loaded as a profile
    first, so an error in it names the file."""
    path = resolve_profile_path(name_or_path)
    load_profile(path)
    raw = tomllib.loads(path.read_text())
    return flatten_tables({k: v for k, v in raw.items() if isinstance(v, dict)})


def flatten_tables(raw: Mapping[str, Any], prefix: str = "") -> dict[str, dict[str, Any]]:
    """Nested TOML tables as dotted section -> key -> value (each section with the values it sets)."""
    out: dict[str, dict[str, Any]] = {}
    for name, table in raw.items():
        section = prefix + name
        values = {k: v for k, v in table.items() if not isinstance(v, Mapping)}
        if values:
            out[section] = values
        out |= flatten_tables({k: v for k, v in table.items() if isinstance(v, Mapping)}, section + ".")
    return out


def apply_overrides(profile: Any, changes: Mapping[str, Mapping[str, Any]], reason: str) -> Any:
    """``profile.with_overrides(changes, reason)``: ``changes`` merged over the profile's values and the
    whole profile built again by :func:`build`, the loader's own checks; the values that changed are
    appended to ``source_overrides`` and folded, one by one, into ``source_hash``."""
    from app.config.schema import Override, Profile

    if not isinstance(reason, str) or not reason.strip():
        raise ConfigError(f"overrides {changes!r} need a reason (it is recorded in the profile's provenance)")
    where = f"profile {profile.name!r} override ({reason})"
    if not isinstance(changes, Mapping):
        raise ConfigError(
            f"{where}: changes = {changes!r} must be a table of section -> key -> value, "
            'e.g. {"collect.planar": {"samples": 300}}'
        )
    raw = _raw_of(profile)
    for section, values in changes.items():
        nested: Any = _plain(values)
        for name in reversed(_section_path(Profile, section, where)):
            nested = {name: nested}
        raw = _merge(raw, nested)
    built = build(Profile, raw, where, prefix="")
    before = dict(_leaves(profile))
    new = tuple(
        Override(key, value, reason)
        for key, value in _leaves(built)
        if key not in before or before[key] != value
    )
    if not new:
        return profile
    digest = profile.source_hash
    for item in new:
        digest = _fold(digest, item)
    return dataclasses.replace(
        built,
        source_path=profile.source_path,
        source_hash=digest,
        source_overrides=(*profile.source_overrides, *new),
    )


def _fold(digest: str, item: Any) -> str:
    """The hash of a profile whose hash was ``digest``, with one more override (its key and value; the
    reason is commentary and stays out)."""
    value = json.dumps(item.to_json()["value"], sort_keys=True)
    return hashlib.sha256(f"{digest}\n{item.key} = {value}".encode()).hexdigest()[:16]


def _section_path(cls: type, section: Any, where: str) -> list[str]:
    """``"collect.planar"`` -> ``["collect", "planar"]``, each part a table of the schema."""
    if not isinstance(section, str) or not section:
        raise ConfigError(f"{where}: section {section!r} must be a table name such as 'collect.planar'")
    parts = section.split(".")
    for i, part in enumerate(parts):
        hints = _hints(cls)
        tables = sorted(n for n, h in hints.items() if dataclasses.is_dataclass(h))
        if part not in tables:
            inside = f" in [{'.'.join(parts[:i])}]" if i else ""
            raise ConfigError(
                f"{where}: unknown section {'.'.join(parts[: i + 1])!r}{inside}; "
                f"sections here: {', '.join(tables)}"
            )
        cls = hints[part]
    return parts


def _raw_of(obj: Any) -> dict[str, Any]:
    """A built dataclass back as the TOML table that builds it (None = unset, left out)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.name.startswith("source_") or value is None:
            continue
        out[f.name] = _raw_of(value) if dataclasses.is_dataclass(value) else _plain(value)
    return out


def _plain(value: Any) -> Any:
    """Values from code in TOML's shapes: tuples as lists, tables as dicts."""
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def _leaves(obj: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted key, value) of every set value of a built profile (provenance left out)."""
    out = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.name.startswith("source_") or value is None:
            continue
        if dataclasses.is_dataclass(value):
            out += _leaves(value, prefix + f.name + ".")
        else:
            out.append((prefix + f.name, value))
    return out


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


def build(cls: type, raw: dict[str, Any], path: Path | str, prefix: str):
    """Build dataclass ``cls`` from a TOML table, checking keys, types and ranges."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: [{prefix.rstrip('.')}] must be a table, got {raw!r}")
    hints = _hints(cls)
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


def _check(hint: Any, f: dataclasses.Field, value: Any, path: Path | str, key: str) -> Any:
    meta = f.metadata
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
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
        if meta.get("span") and value[0] > value[1]:
            raise ConfigError(
                f"{path}: {key} = {value!r} is an empty range: give [low, high] with low <= high "
                "(equal values fix it)"
            )
        if "choices" in meta:
            bad = [v for v in value if v not in meta["choices"]]
            if bad or not value:
                raise ConfigError(
                    f"{path}: {key} = {value!r} is not allowed: give one or more of "
                    f"{', '.join(map(repr, meta['choices']))}"
                )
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


def _check_rects(value: list, path: Path | str, key: str) -> None:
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


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """A schema class's resolved field types (the schema does not change while the program runs)."""
    return typing.get_type_hints(cls)


def _is_type(value: Any, hint: Any) -> bool:
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint)


def _check_range(v: Any, meta: Mapping[str, Any], path: Path | str, key: str, shown: Any) -> None:
    lo, hi = meta.get("min"), meta.get("max")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        lo_s = "-inf" if lo is None else lo
        hi_s = "inf" if hi is None else hi
        raise ConfigError(f"{path}: {key} = {shown!r} is out of range: allowed [{lo_s}, {hi_s}]")
