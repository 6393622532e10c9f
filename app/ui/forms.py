"""The operator's form rules: what a count, a seed or a number field accepts, and the one message
each refusal gives (the pane shows it beside the form and as a notification)."""

from __future__ import annotations

from app.errors import ConfigError


class FieldError(ConfigError):
    """A form value the app will not use; the message names the field, the value and the fix."""


def count(text: str, what: str, *, blank: int | None = None, blank_means: str = "") -> int | None:
    """A count of at least 1 (samples, trials, epochs). Blank gives ``blank`` when the field allows it
    (``None``: the caller's default applies), else it is refused like any other bad value."""
    return whole_number(text, what, minimum=1, blank=blank, blank_means=blank_means)


def whole_number(
    text: str, what: str, *, minimum: int, blank: int | None = None, blank_means: str = ""
) -> int | None:
    """An integer ``>= minimum``. Blank returns ``blank`` when ``blank_means`` says what blank does."""
    raw = text.strip()
    hint = f", or leave it blank for {blank_means}" if blank_means else ""
    rule = f"{what} must be a whole number of at least {minimum}{hint}"
    if not raw:
        if blank_means:
            return blank
        raise FieldError(f"{what} is empty: {rule}")
    try:
        value = int(raw)
    except ValueError:
        raise FieldError(f"{what} {raw!r} is refused: {rule}") from None
    if value < minimum:
        raise FieldError(f"{what} {value} is refused: {rule}")
    return value


def seed(text: str) -> int:
    """A seed: a whole number of at least 0; blank is seed 0."""
    value = whole_number(text, "seed", minimum=0, blank=0, blank_means="seed 0")
    return 0 if value is None else value


def number(text: str, what: str, *, low: float, high: float, unit: str = "") -> float:
    """A float within ``[low, high]``."""
    raw = text.strip()
    rule = f"{what} must be a number from {low:g} to {high:g}{(' ' + unit) if unit else ''}"
    try:
        value = float(raw)
    except ValueError:
        raise FieldError(f"{what} {raw!r} is refused: {rule}") from None
    if not low <= value <= high:
        raise FieldError(f"{what} {value:g} is refused: {rule}")
    return value
