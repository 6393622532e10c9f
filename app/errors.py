"""One exception tree. Every message says what happened and what to do next."""


class AppError(Exception):
    """Base of every error the application raises on purpose."""


class ConfigError(AppError):
    """A profile or option is invalid (names the file, the key, the value and what is allowed)."""


class HardwareError(AppError):
    """A device is unreachable, stopped, faulted or returned something unusable."""


class SafetyError(AppError):
    """A command was refused by the safety filter, or a safety condition stopped motion."""


class PlanningError(AppError):
    """No motion exists: out of reach, near a singularity, or the trajectory generator failed."""


class DatasetError(AppError):
    """A dataset is missing, incomplete, inconsistent or does not match the requested settings."""


class ModelError(AppError):
    """A stored model is missing, tampered with, or does not fit what asks for it."""
