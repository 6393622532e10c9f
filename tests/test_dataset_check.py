"""check / repair / info and the ``dataset`` CLI: each problem names the sample; exit codes agree."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers_dataset_writer import META, synthetic_image, synthetic_label

from app.cli import dataset_cmd
from app.dataset import DatasetWriter, check_dataset, dataset_info, open_dataset, repair_dataset
from app.errors import DatasetError

REPO = Path(__file__).resolve().parent.parent


def _write(path: Path, n: int) -> Path:
    writer = DatasetWriter.create(path, dict(META, requested_samples=n))
    for i in range(n):
        writer.append(synthetic_image(i), synthetic_label(i))
    writer.close(end=True)
    return path


def _replace_line(path: Path, number: int, edit) -> None:
    lines = (path / "labels.jsonl").read_text().splitlines()
    lines[number] = edit(lines[number])
    (path / "labels.jsonl").write_text("\n".join(lines) + "\n")


def _damage(path: Path) -> None:
    """Index 2: truncated image; index 4: malformed row; index 6: non-unit quaternion."""
    png = path / "images" / "000002.png"
    png.write_bytes(png.read_bytes()[:300])
    _replace_line(path, 4, lambda s: s.replace('"t_xyz_m":[', '"t_xyz_m":["oops",'))

    def scale_q(line: str) -> str:
        row = json.loads(line)
        row["q_wxyz"] = [1.01 * v for v in row["q_wxyz"]]
        return json.dumps(row)

    _replace_line(path, 6, scale_q)


def test_check_is_clean_on_a_fresh_dataset_with_ranges(tmp_path):
    report = check_dataset(_write(tmp_path / "ds", 10))
    assert report.ok and report.samples == 10 and report.problems == [] and report.notes == []
    labels = [synthetic_label(i) for i in range(10)]
    tx = [lab["t_xyz_m"][0] for lab in labels]
    assert report.label_ranges["t_x_m"] == pytest.approx([min(tx), max(tx)])
    yaw_deg = [np.degrees(0.001 * i - 0.2) for i in range(10)]
    assert report.label_ranges["yaw_deg"] == pytest.approx([min(yaw_deg), max(yaw_deg)], abs=1e-9)
    assert report.label_ranges["roll_deg"] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert set(report.label_ranges) >= {"t_y_m", "t_z_m", "pitch_deg", "angle_deg"}


def test_check_flags_truncated_image_malformed_row_and_non_unit_quaternion(tmp_path):
    path = _write(tmp_path / "ds", 8)
    _damage(path)
    report = check_dataset(path)
    assert not report.ok and report.samples == 8 and len(report.problems) == 3, report.problems
    by_index = {
        i: [p for p in report.problems if f"sample index {i} (images/00000{i}.png)" in p] for i in (2, 4, 6)
    }
    assert "image does not decode" in by_index[2][0]
    assert "malformed label row" in by_index[4][0] and "line 5" in by_index[4][0]
    assert "q_wxyz is not unit" in by_index[6][0]
    with pytest.raises(DatasetError, match=r"line 5 is malformed.*dataset repair"):
        open_dataset(path)  # the reader refuses a broken middle row rather than skipping it


def test_repair_drops_the_bad_samples_and_says_which(tmp_path):
    path = _write(tmp_path / "ds", 8)
    _damage(path)
    report = repair_dataset(path)
    assert report.samples == 5 and len(report.dropped) == 3, report.dropped
    for i in (2, 4, 6):
        assert any(f"sample index {i} (images/00000{i}.png)" in d for d in report.dropped), i
    assert check_dataset(path).ok and check_dataset(path).notes == []
    ds = open_dataset(path)
    np.testing.assert_array_equal(ds.labels["index"], [0, 1, 3, 5, 7])
    assert not (path / "images" / "000002.png").exists()
    assert ds.labels["t_xyz_m"][3].tolist() == synthetic_label(5)["t_xyz_m"]  # kept rows unchanged
    assert repair_dataset(path).dropped == []  # a second repair finds nothing


def test_info_summarises_without_decoding(tmp_path):
    info = dataset_info(_write(tmp_path / "ds", 30))
    assert info["samples"] == 30 and info["requested_samples"] == 30 and info["ended"]
    assert info["segments"] == 2 and info["index_range"] == [0, 29]
    assert info["bytes_per_sample"] > 0 and info["meta"]["profile_hash"] == META["profile_hash"]


def _cli(argv: list[str], capsys) -> tuple[int, dict]:
    parser = argparse.ArgumentParser()
    dataset_cmd.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    code = args.func(args)
    return code, json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_cli_check_json_exit_code_agrees_with_ok(tmp_path, capsys):
    path = _write(tmp_path / "ds", 8)
    code, result = _cli(["dataset", "check", str(path), "--json"], capsys)
    assert code == 0 and result["ok"] is True and result["samples"] == 8 and "t_x_m" in result["label_ranges"]
    _damage(path)
    code, result = _cli(["dataset", "check", str(path), "--json"], capsys)
    assert code == 1 and result["ok"] is False and len(result["problems"]) == 3
    code, result = _cli(["dataset", "repair", str(path), "--json"], capsys)
    assert code == 0 and result["samples"] == 5 and len(result["dropped"]) == 3
    code, result = _cli(["dataset", "info", str(path), "--json"], capsys)
    assert code == 0 and result["samples"] == 5


def test_python_m_app_dataset_check_exit_code(tmp_path):
    path = _write(tmp_path / "ds", 4)
    _damage_one = path / "images" / "000001.png"
    _damage_one.write_bytes(b"not a png")
    proc = subprocess.run(
        [sys.executable, "-m", "app", "dataset", "check", str(path), "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert proc.returncode == 1 and result["ok"] is False, proc.stderr
    assert "sample index 1 (images/000001.png): image does not decode" in result["problems"][0]
    missing = subprocess.run(
        [sys.executable, "-m", "app", "dataset", "info", str(tmp_path / "nope"), "--json"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert missing.returncode == 2 and "meta.json is missing" in json.loads(missing.stdout)["error"]
