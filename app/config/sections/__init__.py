"""The profile's sections, one frozen dataclass per TOML table, grouped by what they configure.

``app/config/schema.py`` assembles them into ``Profile`` and re-exports every class: import them from
there (``from app.config.schema import CameraConfig``).
"""
