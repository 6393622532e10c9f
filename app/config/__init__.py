"""Profiles: TOML files validated on load into frozen dataclasses."""

from app.config.loader import load_profile, profile_hash, resolve_profile_path
from app.config.schema import Profile

__all__ = ["Profile", "load_profile", "profile_hash", "resolve_profile_path"]
