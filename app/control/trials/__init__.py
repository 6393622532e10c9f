"""Trials: the batch runner (placing, one coarse-to-fine attempt, the verdict) and the crash-safe
trial log with its summary."""

from app.control.trials.log import TrialLog, read_trial_log, summarise
from app.control.trials.runner import TrialOptions, TrialProgress, TrialRunner

__all__ = ["TrialLog", "TrialOptions", "TrialProgress", "TrialRunner", "read_trial_log", "summarise"]
