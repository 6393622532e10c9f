"""The operator UI's rules without the app: what a form value accepts and the message a refusal gives,
the rate line after a stop, the progress line once a job ended, the rate-limited lag warning, and the
trial log rows."""

from __future__ import annotations

import logging
from types import SimpleNamespace

import pytest
from trial_records import record_json

from app.control.trials import TrialRecord
from app.sim.clock import LagReport
from app.ui import forms
from app.ui.screens.collect import progress_text
from app.ui.screens.log_view import trial_row
from app.ui.screens.trials import rate_text


@pytest.mark.parametrize("text", ["0", "-5", "-3"])
def test_a_count_below_one_is_refused_with_one_message(text):
    with pytest.raises(forms.FieldError) as samples:
        forms.count(text, "samples", blank_means="the planar default (1300)")
    with pytest.raises(forms.FieldError) as batch:
        forms.count(text, "batch size")
    assert str(samples.value) == (
        f"samples {int(text)} is refused: samples must be a whole number of at least 1, or leave it blank "
        "for the planar default (1300)"
    )
    assert (
        str(batch.value)
        == f"batch size {int(text)} is refused: batch size must be a whole number of at least 1"
    )


def test_blank_means_the_default_only_where_the_field_says_so():
    assert forms.count("", "samples", blank_means="the default") is None
    assert forms.count(" 12 ", "samples") == 12
    with pytest.raises(forms.FieldError, match="batch size is empty: batch size must be a whole number"):
        forms.count("", "batch size")
    with pytest.raises(forms.FieldError, match="'12a' is refused"):
        forms.count("12a", "samples")
    assert forms.whole_number("", "seed", minimum=0, blank=0, blank_means="seed 0") == 0


def test_numbers_keep_to_their_range():
    assert forms.number("0.05", "grasp depth", low=0.0, high=0.5, unit="m") == pytest.approx(0.05)
    with pytest.raises(
        forms.FieldError, match=r"opening 200 is refused: opening must be a number from 0 to 160 mm"
    ):
        forms.number("200", "opening", low=0.0, high=160.0, unit="mm")
    with pytest.raises(forms.FieldError, match="'x' is refused"):
        forms.number("x", "yaw range", low=0.0, high=180.0)


def test_the_rate_line_counts_a_stopped_trial():
    assert rate_text({}) == "no trials in this batch yet"
    stopped_first = {"trials": 0, "cancelled": 1}
    assert (
        rate_text(stopped_first)
        == "no finished trials in this batch; 1 stopped by the operator (not counted)"
    )
    later = {"trials": 2, "successes": 1, "success_rate": 0.5, "ci95": [0.09, 0.91], "cancelled": 1}
    assert rate_text(later).startswith("1/2 succeeded") and "1 stopped by the operator" in rate_text(later)


def test_the_progress_line_says_how_a_job_ended_without_a_stale_eta():
    p = SimpleNamespace(samples=79, target=300, rate_sps=41.0, eta_s=5.4, segment_id=3)
    running = progress_text(p, SimpleNamespace(running=True, status="running")).plain
    assert running == "79/300 samples  41.0/s  ETA 5 s  segment 3"
    stopped = progress_text(p, SimpleNamespace(running=False, status="stopped")).plain
    assert stopped == "79/300 samples  STOPPED  (41.0/s)" and "ETA" not in stopped
    assert "DONE" in progress_text(p, SimpleNamespace(running=False, status="done")).plain


def test_lag_warnings_are_summarised(caplog):
    now = [0.0]
    report = LagReport(every_s=10.0, now=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="app.sim.clock"):
        report.fell_behind(0.03)  # the first: at once
        for i in range(50):  # fifty more within 5 s: no line yet
            now[0] = 0.1 * (i + 1)
            report.fell_behind(0.02 + 0.001 * i)
        assert len(caplog.records) == 1 and "fell 30 ms behind" in caplog.records[0].getMessage()
        now[0] = 10.5
        report.fell_behind(0.025)  # the interval is over: one summary of the 51
        report.flush()  # nothing left to say: no line
    assert len(caplog.records) == 2
    summary = caplog.records[1].getMessage()
    assert "51 more times in the last 10 s (worst 69 ms)" in summary


def test_trial_rows_read_a_log_record():
    line = {**record_json(4, "failure", 4.2, None, failure_kind="not_held"), "failure_reason": "x" * 90}
    line["duration_s"] = 12.345
    row = trial_row(TrialRecord.from_json(line, "test"))
    assert row == ("5", "failure", "not_held", "x" * 60, "4.2", "-", "12.3")
