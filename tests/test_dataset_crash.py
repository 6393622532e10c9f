"""Crash safety: SIGKILL a real writer process at random moments; every listed sample stays readable."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from helpers_dataset_writer import META, synthetic_image, synthetic_label

from app.dataset import DatasetWriter, check_dataset, open_dataset, to_storage

HELPER = Path(__file__).with_name("helpers_dataset_writer.py")
TOTAL = 1500  # more than five 400 ms runs can write, so every kill lands mid-collection


def _start_writer(path: Path) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, str(HELPER), str(path), str(TOTAL), "--sync-every", "7"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
    return proc


def _assert_listed_samples_are_the_written_ones(path: Path, check_images: bool) -> int:
    ds = open_dataset(path)
    np.testing.assert_array_equal(ds.labels["index"], np.arange(len(ds)))  # consecutive, unique
    for i in range(len(ds)):
        assert ds.labels["t_xyz_m"][i].tolist() == synthetic_label(i)["t_xyz_m"]
    if check_images and len(ds):
        images = ds.images()
        for i in range(len(ds)):
            np.testing.assert_array_equal(images[i], to_storage(synthetic_image(i)), err_msg=f"index {i}")
    return len(ds)


def test_sigkill_at_random_moments_then_resume_to_exact_count(tmp_path):
    path = tmp_path / "ds"
    rng = random.Random(20240613)
    counts = []
    for kill in range(5):
        proc = _start_writer(path)
        delay_s = rng.uniform(0.05, 0.4)
        time.sleep(delay_s)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stdout.close()
        proc.stderr.close()
        assert proc.returncode == -signal.SIGKILL, f"kill {kill}: writer ended before the kill"
        if not (path / "meta.json").exists():
            counts.append(0)  # killed before create finished: nothing listed yet
            continue
        # straight after the kill, before any repair: every listed sample is complete
        report = check_dataset(path)
        assert report.ok, f"kill {kill} after {delay_s:.3f} s: {report.problems}"
        counts.append(_assert_listed_samples_are_the_written_ones(path, check_images=kill == 4))
    assert counts == sorted(counts) and 0 < counts[-1] < TOTAL, counts

    proc = _start_writer(path)  # resumes (repairing the tail) and finishes
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert out.strip() == f"done {TOTAL}"
    report = check_dataset(path)
    assert report.ok and report.notes == [] and report.samples == TOTAL, report
    assert _assert_listed_samples_are_the_written_ones(path, check_images=True) == TOTAL
    meta = open_dataset(path).meta
    assert meta["end_time"] is not None and meta["requested_samples"] == TOTAL


def test_resume_repairs_a_torn_line_and_orphan_image_and_says_so(tmp_path):
    path = tmp_path / "ds"
    writer = DatasetWriter.create(path, META)
    for i in range(5):
        writer.append(synthetic_image(i), synthetic_label(i))
    writer.close(end=False)
    # what a kill between image and label, or inside the label write, leaves behind
    (path / "images" / "000005.png").write_bytes((path / "images" / "000004.png").read_bytes())
    (path / "images" / "000006.png.tmp").write_bytes(b"\x89PNG partial")
    with open(path / "labels.jsonl", "ab") as f:
        f.write(b'{"index":5,"segment":0,"image":"images/000005.png","t_xyz_m":[0.0')
    report = check_dataset(path)
    assert report.ok and report.samples == 5  # readers ignore the leftovers ...
    assert any("incomplete last line" in n for n in report.notes)  # ... and check mentions them
    assert any("orphan image images/000005.png" in n for n in report.notes)
    assert len(open_dataset(path)) == 5

    writer = DatasetWriter.resume(path, META)
    dropped = "\n".join(writer.dropped)
    assert "incomplete last line" in dropped and "orphan image images/000005.png" in dropped
    assert "images/000006.png.tmp" in dropped
    assert writer.next_index == 5
    writer.append(synthetic_image(5), synthetic_label(5))
    writer.close()
    report = check_dataset(path)
    assert report.ok and report.notes == [] and report.samples == 6
    np.testing.assert_array_equal(open_dataset(path).image(5), to_storage(synthetic_image(5)))
