"""Every profile key the honest twin bench added is validated: a bad value stops with an error naming
``section.key``, the value and what is allowed."""

from __future__ import annotations

import pytest

from app.config import load_profile
from app.errors import ConfigError

BAD_VALUES = [  # (section, key, bad value, words the error must contain)
    ("camera", "shot_noise", -1.0, "out of range"),
    ("camera", "auto_exposure", "yes", "wrong type"),
    ("camera", "exposure_gain", 0.0, "out of range"),
    ("camera", "ae_target", 300.0, "out of range"),
    ("camera", "auto_white_balance", 1, "wrong type"),
    ("camera", "white_balance_k", 500.0, "out of range"),
    ("camera", "auto_time_constant_s", 0.0, "out of range"),
    ("camera", "distortion_k1", 0.9, "out of range"),
    ("camera", "distortion_k2", -0.9, "out of range"),
    ("camera", "exposure_time_s", 0.5, "out of range"),
    ("camera", "jpeg_quality", 101, "out of range"),
    ("camera", "sim_latency_s", -0.01, "out of range"),
    ("scene", "shadows", "on", "wrong type"),
    ("scene", "shadow_size_px", 8, "out of range"),
    ("scene", "table_texture", "marble", "choose one of"),
    ("scene", "clutter_count", 9, "out of range"),
    ("scene", "clutter_clearance_m", 0.0, "out of range"),
    ("scene", "object_rgb", [0.1, 0.2], "exactly 3 items"),
    ("scene", "object_label", "no", "wrong type"),
    ("scene", "specular", 2.0, "out of range"),
    ("scene", "light_count", 4, "out of range"),
    ("scene", "light_temperature_k", 100.0, "out of range"),
    ("trials", "placement", "anywhere", "choose one of"),
    ("trials", "view_margin_m", -0.1, "out of range"),
    ("trials", "accuracy_mm", 0.0, "out of range"),
    ("trials", "accuracy_deg", 200.0, "out of range"),
    ("randomize", "per", "frame", "choose one of"),
    ("randomize", "seed", -1, "out of range"),
    ("randomize", "light_count", [3, 1], "empty range"),
    ("randomize", "light_count", [1, 2, 3], "exactly 2 items"),
    ("randomize", "light_offset_m", 5.0, "out of range"),
    ("randomize", "light_intensity", [0.5, 3.0], "out of range"),
    ("randomize", "light_temperature_k", [7000.0, 3000.0], "empty range"),
    ("randomize", "table_textures", ["wood", "marble"], "give one or more of"),
    ("randomize", "table_textures", [], "give one or more of"),
    ("randomize", "table_rgb_jitter", 2.0, "out of range"),
    ("randomize", "clutter_count", [0, 9], "out of range"),
    ("randomize", "object_rgb_jitter", -0.1, "out of range"),
    ("randomize", "object_label_probability", 1.5, "out of range"),
    ("randomize", "object_scale", [1.2, 0.8], "empty range"),
    ("randomize", "object_mass_scale", [0.0, 1.0], "out of range"),
    ("randomize", "object_friction", [1.0, 0.5], "empty range"),
    ("randomize", "exposure_gain", [0.0, 1.0], "out of range"),
    ("randomize", "white_balance_k", [6000.0, 4000.0], "empty range"),
    ("randomize", "noise_std", [0.0, 60.0], "out of range"),
    ("randomize", "mount_offset_mm", 25.0, "out of range"),
    ("randomize", "mount_tilt_deg", -1.0, "out of range"),
]


@pytest.mark.parametrize(("section", "key", "value", "words"), BAD_VALUES, ids=lambda v: str(v))
def test_a_bad_bench_key_names_itself_the_value_and_what_is_allowed(section, key, value, words):
    profile = load_profile("sim")
    with pytest.raises(ConfigError) as err:
        profile.with_overrides({section: {key: value}}, reason="test")
    message = str(err.value)
    assert f"{section}.{key}" in message and words in message, message


@pytest.mark.parametrize("name", ["bench-near", "bench-paper", "bench-shifted"])
def test_the_bench_conditions_load(name):
    profile = load_profile(name)
    assert profile.name == name and profile.kind == "sim"
    assert (profile.trials.placement == "near") == (name == "bench-near")
    assert (profile.randomize.per == "trial") == (name == "bench-shifted")
