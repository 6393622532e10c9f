"""Trials: the batch runner (placing, one coarse-to-fine attempt, the verdict), the trial record (one
log line, typed and checked when read back), the crash-safe trial log with its summary, and the contact
sheets of failed trials."""

from app.control.trials.failure_sheet import render_failure_sheet, sheet_file_name, true_correction
from app.control.trials.log import TrialLog, read_trial_log, read_trial_records, summarise
from app.control.trials.record import TrialRecord, TrialStage
from app.control.trials.runner import TrialOptions, TrialProgress, TrialRunner

__all__ = [
    "TrialLog",
    "TrialOptions",
    "TrialProgress",
    "TrialRecord",
    "TrialRunner",
    "TrialStage",
    "read_trial_log",
    "read_trial_records",
    "render_failure_sheet",
    "sheet_file_name",
    "summarise",
    "true_correction",
]
