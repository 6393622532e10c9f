"""Field helpers that attach the allowed range or choices to a dataclass field."""

from __future__ import annotations

from dataclasses import field
from typing import Any


def num(default: float | int, lo: float | None = None, hi: float | None = None, doc: str = "") -> Any:
    """A number with an inclusive allowed range."""
    return field(default=default, metadata={"min": lo, "max": hi, "doc": doc})


def vec(default: tuple, lo: float | None = None, hi: float | None = None, doc: str = "") -> Any:
    """A fixed-length list of numbers (its length is the default's); each item within [lo, hi]."""
    return field(default=tuple(default), metadata={"min": lo, "max": hi, "len": len(default), "doc": doc})


def span(default: tuple, lo: float | None = None, hi: float | None = None, doc: str = "") -> Any:
    """A (low, high) range of numbers, each within [lo, hi], low <= high (low == high fixes the value)."""
    return field(default=tuple(default), metadata={"min": lo, "max": hi, "len": 2, "span": True, "doc": doc})


def rects(doc: str = "") -> Any:
    """Rectangles in image fractions, flat: x0, y0, x1, y1 per rectangle (any count, 0 = none)."""
    return field(default=(), metadata={"min": 0.0, "max": 1.0, "rects": True, "doc": doc})


def flag(default: bool, doc: str = "") -> Any:
    """A true/false switch."""
    return field(default=default, metadata={"doc": doc})


def choice(default: str, choices: tuple[str, ...], doc: str = "") -> Any:
    return field(default=default, metadata={"choices": choices, "doc": doc})


def text(default: str, doc: str = "") -> Any:
    return field(default=default, metadata={"doc": doc})


def section(cls: type) -> Any:
    return field(default_factory=cls)
