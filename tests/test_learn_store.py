"""The model store: round trip, and refusals of a malicious pickle, tampered weights, a wrong input size."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch

from app.errors import ModelError
from app.learn.model import build_model, parse_arch
from app.learn.preprocess import Normalisation
from app.learn.store import (
    META_FILE,
    WEIGHTS_FILE,
    ModelStore,
    load_model,
    round_to_stored_dtype,
    save_model,
)


class WritesAFileWhenUnpickled:
    """Unpickling this calls open(path, 'w'): the file appearing would prove the pickle was run."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def small_norm(input_size: int = 32) -> Normalisation:
    return Normalisation(
        input_size_px=input_size,
        storage_size_px=(160, 120),
        image_mean=(0.1, 0.2, 0.6),
        image_std=(0.1, 0.1, 0.2),
        t_mean_m=(0.0, 0.001, -0.002),
        t_scale_m=0.02,
    )


@pytest.fixture
def model_dir(tmp_path):
    torch.manual_seed(0)
    net = build_model(parse_arch("paper+coordconv", 32))
    folder = tmp_path / "models" / "cube" / "xy_yaw"
    save_model(folder, net, small_norm(), {"object": "cube", "family": "xy_yaw"})
    return folder


def test_round_trip_gives_the_same_network(model_dir):
    loaded = ModelStore(model_dir.parents[1]).get("cube", "xy_yaw", input_size_px=32)
    meta = json.loads((model_dir / META_FILE).read_text())
    assert meta["arch"]["name"] == "paper+coordconv" and meta["input_size_px"] == 32
    assert meta["software_version"] and len(meta["weights_sha256"]) == 64
    assert loaded.norm == small_norm()
    torch.manual_seed(0)
    reference = build_model(parse_arch("paper+coordconv", 32)).eval()
    x = torch.randn(2, 3, 32, 32)
    with torch.inference_mode():
        for a, b in zip(loaded.net(x), reference(x), strict=True):
            torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_float16_weights_halve_the_file_and_load_as_the_rounded_network(tmp_path):
    torch.manual_seed(0)
    net = build_model(parse_arch("paper+bn+yaw", 32))
    with torch.no_grad():  # batch-norm statistics away from their defaults, so they are stored too
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-1, 1), m.running_var.uniform_(0.5, 2)
    full, half = tmp_path / "full" / "cube" / "planar", tmp_path / "half" / "cube" / "planar"
    save_model(full, net, small_norm(), {}, weights_dtype="float32")
    save_model(half, net, small_norm(), {}, weights_dtype="float16")
    ratio = (half / WEIGHTS_FILE).stat().st_size / (full / WEIGHTS_FILE).stat().st_size
    assert 0.49 < ratio < 0.51
    assert json.loads((half / META_FILE).read_text())["weights_dtype"] == "float16"
    a, b = load_model(full).net, load_model(half).net
    assert all(p.dtype == torch.float32 for p in b.parameters())  # inference runs in float32
    round_to_stored_dtype(net, "float16")  # what training does before it records the metrics
    x = torch.randn(2, 3, 32, 32)
    with torch.inference_mode():
        for got, want in zip(b(x), net.eval()(x), strict=True):
            torch.testing.assert_close(got, want, rtol=0, atol=0)
        assert not torch.equal(a(x)[0], b(x)[0])  # the rounding did change something


def test_a_weight_too_large_for_float16_is_refused_with_the_fix(tmp_path):
    net = build_model(parse_arch("paper", 32))
    with torch.no_grad():
        net.head[-1].bias[0] = 1e6  # float16 tops out at 65504
    with pytest.raises(ModelError, match='weights_dtype = "float32"'):
        save_model(tmp_path / "m", net, small_norm(), {}, weights_dtype="float16")
    assert not (tmp_path / "m" / WEIGHTS_FILE).exists()
    save_model(tmp_path / "m", net, small_norm(), {}, weights_dtype="float32")  # float32 keeps it


@pytest.mark.parametrize("via_torch_save", [False, True])
def test_malicious_pickle_is_refused_without_unpickling(model_dir, tmp_path, via_torch_save):
    marker = tmp_path / "pwned.txt"
    payload = {"weights": WritesAFileWhenUnpickled(marker)}
    weights = model_dir / WEIGHTS_FILE
    if via_torch_save:
        torch.save(payload, weights)  # a .pt zip holding the pickle
    else:
        weights.write_bytes(pickle.dumps(payload))
    with pytest.raises(ModelError, match="pickle") as err:
        load_model(model_dir)
    assert "refused" in str(err.value)
    assert not marker.exists()


def test_pickle_dropped_beside_missing_weights_is_named(model_dir, tmp_path):
    marker = tmp_path / "pwned.txt"
    (model_dir / WEIGHTS_FILE).unlink()
    (model_dir / "model.pt").write_bytes(pickle.dumps(WritesAFileWhenUnpickled(marker)))
    with pytest.raises(ModelError, match=r"model\.pt: pickled weights are refused"):
        load_model(model_dir)
    assert not marker.exists()


def test_tampered_weights_are_refused(model_dir):
    weights = model_dir / WEIGHTS_FILE
    data = bytearray(weights.read_bytes())
    data[-100] ^= 0x01  # one bit of one float in the last tensor
    weights.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="does not match its metadata"):
        load_model(model_dir)


@pytest.mark.parametrize(
    ("key", "value"), [("t_gain", [1.0, 40.0, 1.0]), ("yaw_gain", float("nan")), ("t_offset_m", [0, 0, 2.0])]
)
def test_an_implausible_output_calibration_is_refused(model_dir, key, value):
    meta = json.loads((model_dir / META_FILE).read_text())
    meta["normalisation"][key] = value  # model.json edited by hand: not a calibration any fit makes
    (model_dir / META_FILE).write_text(json.dumps(meta))
    with pytest.raises(
        ModelError, match=r"output calibration is not one a fit makes.*python -m app calibrate"
    ):
        load_model(model_dir)


def test_input_size_mismatch_is_refused(model_dir):
    with pytest.raises(ModelError, match=r"takes 32x32 input, but 64x64 was asked for.*--input-size 64"):
        load_model(model_dir, input_size_px=64)


def test_missing_model_says_how_to_train_it(tmp_path, model_dir):
    store = ModelStore(model_dir.parents[1])
    with pytest.raises(ModelError) as err:
        store.get("bottle", "xy_yaw")
    text = str(err.value)
    assert "bottle" in text and "cube/xy_yaw" in text
    assert "python -m app train --dataset DATASET_DIR --object bottle --family xy_yaw" in text
    assert [m["family"] for m in store.list_models()] == ["xy_yaw"]


def test_non_safetensors_garbage_is_refused(model_dir):
    (model_dir / WEIGHTS_FILE).write_bytes(np.arange(40, dtype=np.uint8).tobytes())
    with pytest.raises(ModelError, match="not a safetensors file"):
        load_model(model_dir)
