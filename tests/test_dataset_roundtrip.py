"""Dataset writer + reader: exact round trip, training loader, resume rules, refusals with clear text."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers_dataset_writer import META, synthetic_image, synthetic_label

from app.dataset import (
    DatasetWriter,
    check_dataset,
    load_for_training,
    open_dataset,
    to_storage,
)
from app.errors import DatasetError

REPO = Path(__file__).resolve().parent.parent


def _write(path, n, meta=META, start_segment=0):
    writer = DatasetWriter.create(path, dict(meta, requested_samples=n))
    for i in range(n):
        label = synthetic_label(i)
        label["segment"] += start_segment
        assert writer.append(synthetic_image(i), label) == i
    writer.close(end=True)
    return writer


def test_round_trip_labels_exact_and_images_equal_to_storage(tmp_path):
    writer = _write(tmp_path / "ds", 40)
    assert writer.count == 40 and writer.next_index == 40
    ds = open_dataset(tmp_path / "ds")
    assert len(ds) == 40
    assert ds.meta["object"] == "cube" and ds.meta["storage_size_px"] == [160, 120]
    assert ds.meta["end_time"] is not None and ds.meta["start_time"] <= ds.meta["end_time"]
    np.testing.assert_array_equal(ds.labels["index"], np.arange(40))
    for i in range(40):
        want = synthetic_label(i)
        assert ds.labels["segment"][i] == want["segment"]
        for key in ("t_xyz_m", "q_wxyz", "tcp_pose_in_base", "state_timestamps_s"):
            assert ds.labels[key][i].tolist() == [float(v) for v in want[key]], key  # bit-exact
        assert ds.labels["frame_timestamp_s"][i] == want["frame_timestamp_s"]
    images = ds.images()
    assert images.shape == (40, 120, 160, 3) and images.dtype == np.uint8
    for i in (0, 17, 39):
        expected = to_storage(synthetic_image(i))
        np.testing.assert_array_equal(ds.image(i), expected)
        np.testing.assert_array_equal(images[i], expected)
    assert check_dataset(tmp_path / "ds").ok


def test_to_storage_resizes_full_frame_without_crop():
    image = np.zeros((480, 640, 3), np.uint8)
    image[:, :320] = (255, 0, 0)  # left half red: no crop keeps exactly half the columns red
    small = to_storage(image)
    assert small.shape == (120, 160, 3) and small.dtype == np.uint8
    assert (small[:, :80] == (255, 0, 0)).all() and (small[:, 80:] == 0).all()
    with pytest.raises(DatasetError, match="uint8 RGB"):
        to_storage(np.zeros((480, 640), np.uint8))


def test_load_for_training_joins_runs_with_unique_segments_and_stable_hash(tmp_path):
    _write(tmp_path / "a", 30)
    _write(tmp_path / "b", 20, dict(META, run_id="b"))
    data = load_for_training([tmp_path / "a", tmp_path / "b"])
    assert len(data) == 50 and data.images.shape == (50, 120, 160, 3)
    assert data.t_xyz_m.shape == (50, 3) and data.q_wxyz.shape == (50, 4)
    # both runs use segments 0 and 1 locally; joined they must not share an id
    seg_a, seg_b = set(data.segment[:30].tolist()), set(data.segment[30:].tolist())
    assert seg_a == {0, 1} and seg_b == {2}
    assert data.source_dirs == [str(tmp_path / "a"), str(tmp_path / "b")]
    assert [m["run_id"] for m in data.metas] == ["crash-test", "b"]
    np.testing.assert_array_equal(data.source, [0] * 30 + [1] * 20)
    again = load_for_training([tmp_path / "a", tmp_path / "b"])
    assert again.content_hash == data.content_hash and len(data.content_hash) == 64
    # a copied folder hashes the same (content, not path); one changed label changes the hash
    labels = (tmp_path / "b" / "labels.jsonl").read_text().splitlines()
    row = json.loads(labels[3])
    row["t_xyz_m"][0] += 1e-9
    labels[3] = json.dumps(row)
    (tmp_path / "b" / "labels.jsonl").write_text("\n".join(labels) + "\n")
    assert load_for_training([tmp_path / "a", tmp_path / "b"]).content_hash != data.content_hash


def test_resume_continues_indices_and_clears_end_time(tmp_path):
    _write(tmp_path / "ds", 10)
    moved_p0 = dict(META, p0_pose_in_base=[v + 5e-7 for v in META["p0_pose_in_base"]])  # within 1e-6
    with DatasetWriter.resume(tmp_path / "ds", moved_p0) as writer:
        assert writer.count == 10 and writer.next_index == 10 and writer.dropped == []
        assert writer.meta["end_time"] is None
        writer.meta["requested_samples"] = 99  # a resume may ask for more; close saves it
        for i in range(10, 15):
            assert writer.append(synthetic_image(i), synthetic_label(i)) == i
    ds = open_dataset(tmp_path / "ds")
    np.testing.assert_array_equal(ds.labels["index"], np.arange(15))
    assert ds.meta["end_time"] is None and len(ds.meta["resumed_at"]) == 1
    assert ds.meta["requested_samples"] == 99


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("profile_hash", "ffff0000"),
        ("p0_pose_in_base", [0.1, -0.45, 0.25 + 2e-6, 3.1416, 0.0, 0.0]),
        ("camera", dict(META["camera"], hfov_deg=70.0)),
        ("family", "z_only"),
        ("object", "bottle"),
    ],
)
def test_resume_with_different_settings_is_refused_naming_the_key(tmp_path, key, value):
    _write(tmp_path / "ds", 3)
    before = (tmp_path / "ds" / "meta.json").read_bytes()
    with pytest.raises(DatasetError, match=f"cannot be resumed.*{key}: dataset has") as err:
        DatasetWriter.resume(tmp_path / "ds", dict(META, **{key: value}))
    assert "start a new run folder" in str(err.value)
    assert (tmp_path / "ds" / "meta.json").read_bytes() == before  # a refused folder is untouched


def test_resume_names_every_differing_key(tmp_path):
    _write(tmp_path / "ds", 2)
    with pytest.raises(DatasetError) as err:
        DatasetWriter.resume(tmp_path / "ds", dict(META, profile_hash="x", object="prism"))
    assert "profile_hash:" in str(err.value) and "object:" in str(err.value)


def test_create_refuses_existing_dataset_and_second_writer_is_locked_out(tmp_path):
    _write(tmp_path / "ds", 2)
    with pytest.raises(DatasetError, match="already holds a dataset; resume it"):
        DatasetWriter.create(tmp_path / "ds", META)
    writer = DatasetWriter.resume(tmp_path / "ds", META)
    with pytest.raises(DatasetError, match="being written by another writer"):
        DatasetWriter.resume(tmp_path / "ds", META)
    writer.close()
    DatasetWriter.resume(tmp_path / "ds", META).close()  # the lock went with close


def test_append_refuses_bad_labels_with_the_reason(tmp_path):
    writer = DatasetWriter.create(tmp_path / "ds", META)
    image = synthetic_image(0)
    bad_q = dict(synthetic_label(0), q_wxyz=[1.0, 0.1, 0.0, 0.0])
    with pytest.raises(DatasetError, match="sample 0: q_wxyz is not unit"):
        writer.append(image, bad_q)
    with pytest.raises(DatasetError, match=r"w = -1\.000000 < 0"):
        writer.append(image, dict(synthetic_label(0), q_wxyz=[-1.0, 0.0, 0.0, 0.0]))
    with pytest.raises(DatasetError, match=r"NaN/inf"):
        writer.append(image, dict(synthetic_label(0), t_xyz_m=[np.nan, 0.0, 0.0]))
    with pytest.raises(DatasetError, match=r"missing key.*state_timestamps_s"):
        writer.append(image, {k: v for k, v in synthetic_label(0).items() if k != "state_timestamps_s"})
    with pytest.raises(DatasetError, match="t_xyz_m is not a list of 3"):
        writer.append(image, dict(synthetic_label(0), t_xyz_m=np.zeros(2)))
    assert writer.count == 0
    label = dict(synthetic_label(0), t_xyz_m=np.array([1.0, 2.0, 3.0]), segment=np.int64(4))
    assert writer.append(image, label) == 0  # numpy values are fine
    writer.close()
    ds = open_dataset(tmp_path / "ds")
    assert ds.labels["t_xyz_m"][0].tolist() == [1.0, 2.0, 3.0] and ds.labels["segment"][0] == 4


def test_create_refuses_incomplete_meta(tmp_path):
    with pytest.raises(DatasetError, match="meta is missing profile_hash"):
        DatasetWriter.create(tmp_path / "ds", {k: v for k, v in META.items() if k != "profile_hash"})


def test_open_missing_dataset_says_so(tmp_path):
    with pytest.raises(DatasetError, match=r"not a dataset: meta\.json is missing"):
        open_dataset(tmp_path)


def test_dataset_package_imports_only_numpy_cv2_and_stdlib():
    code = (
        "import sys; before = set(sys.modules); import app.dataset; "
        "print(sorted({m.split('.')[0] for m in set(sys.modules) - before} - set(sys.stdlib_module_names)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert set(ast.literal_eval(out.stdout.strip())) <= {"app", "cv2", "numpy"}, out.stdout
