"""``python -m app demo`` end to end on the twin, at the hidden "tiny" size (a few hundred samples,
two epochs, one trial): the summary is the last stdout line and every file it lists exists."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from app.cli import main
from app.config import load_profile
from app.config.loader import profile_tables
from app.config.schema import train_config_for
from app.control.collection import FAMILY_FIELDS
from app.errors import ConfigError
from app.workflows.demo import PRESETS, RECIPE, YAW_RECIPE, demo_profile
from app.workflows.demo_plots import convergence_stats, min_enclosing_ball
from app.workflows.paths import Paths
from app.workflows.teach import ensure_p0

# The demo's recipe as app/workflows/demo.py carried it in code before it moved to profiles/demo-recipe.toml
# and profiles/demo-recipe-yaw.toml (DEMO_SETTINGS, DEMO_YAW_SETTINGS): the expected table of
# test_the_demo_profile_is_the_one_the_old_settings_made.
TWIN_FINGERS = (0.0, 0.68, 0.24, 1.0, 0.76, 0.68, 1.0, 1.0)
OLD_DEMO_SETTINGS: dict[str, dict[str, Any]] = {
    "motion": {"period_s": 0.008},
    "collect": {"derive_region": True, "camera_fps": 10.0},  # since #16
    "randomize": {"per": "segment", "seed": 0, "mount_offset_mm": 2.0, "mount_tilt_deg": 1.0},
    "collect.planar": {"side_m": 0.05, "rows": 5, "speed_mps": 0.04},
    "collect.cone": {
        "side_m": 0.05,
        "grid": 3,
        "heights": 3,
        "height_min_m": 0.04,
        "height_max_m": 0.13,
        "speed_mps": 0.15,
    },
    "train": {
        "batch_size": 16,
        "lr": 1e-3,
        "arch": "paper+coordconv+bn",
        "input_size_px": 32,
        "lr_patience_epochs": 3,
        "cpu_threads": 1,
        "input_norm": "per_image",  # since #16
        "augment_hue_deg": 8.0,
        "augment_gamma": 0.2,
        "augment_blur_sigma_px": 0.8,
        "augment_noise_std": 0.01,
        "augment_jpeg_quality": 70,
        "augment_erase_p": 0.15,
    },
    "controller": {
        "coarse_speed_mps": 0.1,
        "refine_speed_mps": 0.05,
        "descend_speed_mps": 0.12,
        "coarse_dz_tolerance_m": 0.02,
        "refine_tolerance_m": 0.003,
        "lift_m": 0.06,
        "hold_s": 0.3,
    },
    "trials": {"start_height_m": 0.12, "start_offset_m": 0.02, "object_offset_m": 0.015},
}
OBJECT_SYMMETRY_DEG = {"cube": 90.0, "prism": 0.0, "cylinder": 0.0, "bottle": 0.0}
OLD_DEMO_YAW_SETTINGS: dict[str, dict[str, Any]] = {
    "collect.planar_rot": {
        "side_m": 0.05, "rows": 5, "speed_mps": 0.04, "rot_speed_radps": 0.6, "yaw_range_deg": 45.0,
    },
    "collect.cone_rot": {
        "side_m": 0.05, "grid": 3, "heights": 3, "height_min_m": 0.04, "height_max_m": 0.13,
        "speed_mps": 0.15, "rot_speed_radps": 0.6, "yaw_range_deg": 45.0, "yaw_steps": 5,
    },
    "controller": {"coarse_family": "cone-rot", "refine_family": "planar-rot"},
    "trials": {"yaw_range_deg": 45.0},
    "train": {"arch": "paper+coordconv+bn+yaw", "tool_mask": TWIN_FINGERS},
    "family_train.planar_rot": {"input_size_px": 48},
    "family_train.cone_rot": {"input_size_px": 48, "rotation_loss_weight": 0.1},
}  # fmt: skip


def _old_replace(obj: Any, dotted: str, values: dict[str, Any]) -> Any:
    head, _, rest = dotted.partition(".")
    inner = getattr(obj, head)
    new_inner = _old_replace(inner, rest, values) if rest else dataclasses.replace(inner, **values)
    return dataclasses.replace(obj, **{head: new_inner})


def _old_demo_profile(profile: Any, sizes: Any, object_name: str | None, with_yaw: bool) -> Any:
    """What demo_profile made before the recipe moved into profiles/ (its code, unchanged)."""
    for dotted, values in [*OLD_DEMO_SETTINGS.items(), *(OLD_DEMO_YAW_SETTINGS.items() if with_yaw else [])]:
        profile = _old_replace(profile, dotted, values)
    for family, section in FAMILY_FIELDS.items():
        profile = _old_replace(profile, f"collect.{section}", {"samples": sizes.samples(family)})
    epochs, patience = sizes.epochs, sizes.early_stop_patience_epochs
    if with_yaw:
        epochs, patience = sizes.rot_epochs or epochs, sizes.rot_patience_epochs or patience
    profile = _old_replace(profile, "train", {"epochs": epochs, "early_stop_patience_epochs": patience})
    if object_name:
        profile = _old_replace(profile, "scene", {"object": object_name})
    if with_yaw:  # since #16: the yaw heads learn modulo the object's symmetry (the cube's 90 deg)
        profile = _old_replace(
            profile, "train", {"yaw_symmetry_deg": OBJECT_SYMMETRY_DEG[profile.scene.object]}
        )
    return profile


def _fields(obj: Any, prefix: str = "") -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out |= _fields(value, f"{prefix}{f.name}.")
        elif not f.name.startswith("source_"):
            out[prefix + f.name] = value
    return out


def cli(argv: list[str]) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue()


def _paths(summary: dict) -> list[str]:
    paths = [summary["p0_file"], *summary["plots"].values(), *summary["installed_models"]]
    paths += [d["dir"] for d in summary["datasets"].values()]
    paths += [m["dir"] for m in summary["models"].values()] + [
        m["loss_curve"] for m in summary["models"].values()
    ]
    paths += [summary["trials"][k] for k in ("log", "summary_md", "summary_csv")]
    return paths


def test_tiny_demo_runs_end_to_end_and_lists_existing_files(tmp_path):
    out, models_root = tmp_path / "run", tmp_path / "models"
    code, stdout = cli(
        [
            "demo",
            "--preset",
            "tiny",
            "--out",
            str(out),
            "--json",
            "--install-models",
            "--models-root",
            str(models_root),
        ]
    )
    assert code == 0, stdout
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["ok"] and summary["preset"] == "tiny" and summary["quick"]
    assert summary["trials"]["trials"] == PRESETS["tiny"].trials
    blind = summary["blind"]  # the baseline beside vision, on the same placements
    assert blind["trials"] == PRESETS["tiny"].trials and blind["modes"] == ["blind"]
    assert os.path.exists(blind["log"]) and blind["accurate_rate"] is not None
    lo, hi = summary["trials"]["ci95"]
    assert 0.0 <= lo <= hi <= 1.0
    assert summary["datasets"]["planar"]["samples"] == PRESETS["tiny"].planar_samples
    assert summary["datasets"]["cone"]["samples"] == PRESETS["tiny"].cone_samples
    missing = [p for p in _paths(summary) if not os.path.exists(p)]
    assert not missing, missing
    for family in ("planar", "cone"):
        shipped = models_root / "cube" / family
        assert (shipped / "model.safetensors").stat().st_size < 5e6
        assert json.loads((shipped / "model.json").read_text())["family"] == family
    # a second run into the same folder is refused, not overwritten
    code, stdout = cli(["demo", "--preset", "tiny", "--out", str(out), "--json"])
    assert code == 2 and "not empty" in json.loads(stdout.strip().splitlines()[-1])["error"]


def test_tiny_yaw_demo_uses_the_rotation_families_and_reports_the_yaw_error(tmp_path):
    out, models_root = tmp_path / "run", tmp_path / "models"
    argv = ["demo", "--preset", "tiny", "--yaw", "--out", str(out), "--json", "--install-models"]
    code, stdout = cli([*argv, "--models-root", str(models_root)])
    assert code == 0, stdout
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["with_yaw"] and set(summary["datasets"]) == {"planar-rot", "cone-rot"}
    assert summary["yaw_settings"]["trials"]["yaw_range_deg"] == 45.0
    for family in ("planar-rot", "cone-rot"):
        meta = json.loads((models_root / "cube" / family / "model.json").read_text())
        assert meta["family"] == family and meta["training"]["config"]["arch"].endswith("+yaw")
        recipe = OLD_DEMO_YAW_SETTINGS[f"family_train.{family.replace('-', '_')}"]
        want = {"input_size_px": 32, "rotation_loss_weight": 0.01} | recipe
        assert summary["family_train"][family] == recipe
        assert {k: meta["training"]["config"][k] for k in want} == want and meta["weights_dtype"] == "float16"
        assert (models_root / "cube" / family / "model.safetensors").stat().st_size < 5e6
        assert meta["training"]["config"]["tool_mask"] == list(TWIN_FINGERS)
    labels = [json.loads(line) for line in (out / "datasets" / "cube" / "cone-rot" / "labels.jsonl").open()]
    assert max(abs(row["q_wxyz"][3]) for row in labels) > 0.05  # the yaw varies (sin(15 deg / 2) = 0.13)
    record = json.loads((out / "trials" / "trials.jsonl").read_text().splitlines()[0])
    assert record["yaw_range_deg"] == 45.0 and record["models"]["coarse"]["family"] == "cone-rot"
    refine = [s for s in record["stages"] if s["name"] == "refine"]
    assert not refine or "yaw_error_rad" in refine[0]
    assert "yaw_error_after_refine" in summary["trials"]


def test_the_sim_profile_has_the_settings_the_shipped_models_were_made_with():
    """Plain ``trials`` / ``collect`` on the sim profile must match the demo that trained models/."""
    profile = load_profile("sim")
    recipe, yaw = profile_tables(RECIPE), profile_tables(YAW_RECIPE)
    skipped = ("motion", "train", "family_train", "randomize")  # randomize: the collection's scenes
    mirrored = {k: v for k, v in recipe.items() if k.split(".")[0] not in skipped}
    mirrored |= {k: v for k, v in yaw.items() if k.startswith("collect.")}
    mirrored["train"] = {"tool_mask": tuple(yaw["train"]["tool_mask"])}  # the twin's fingers
    for dotted, values in mirrored.items():
        section = profile
        for name in dotted.split("."):
            section = getattr(section, name)
        for key, value in values.items():
            assert getattr(section, key) == value, f"profiles/sim.toml [{dotted}] {key}"


@pytest.mark.parametrize("family", ["planar", "cone", "planar-rot", "cone-rot"])
def test_the_demo_recipe_profile_trains_as_the_demo_does(family):
    """``python -m app train --profile demo-recipe`` must reproduce the shipped models' recipe."""
    demo = demo_profile(load_profile("sim"), PRESETS["default"], with_yaw=family.endswith("-rot"))
    recipe = train_config_for(load_profile("demo-recipe"), family)
    if family.endswith("-rot"):  # and the object's symmetry, which the demo takes from the twin's object
        assert demo.scene.object == "cube" and recipe.yaw_symmetry_deg == 0.0
        recipe = dataclasses.replace(recipe, yaw_symmetry_deg=90.0)
    assert recipe == train_config_for(demo, family)


@pytest.mark.parametrize("with_yaw", [False, True])
@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_the_demo_profile_is_the_one_the_old_settings_made(preset, with_yaw):
    """The recipe from profiles/demo-recipe*.toml (through the loader and with_overrides) makes the profile
    the demo's code dicts made, field by field: every section the same, and the training of each
    family the run trains the same ([family_train.*] may say it otherwise: demo-recipe.toml also trains
    the rotation families on its own, for ``train --profile demo-recipe``)."""
    sizes, sim = PRESETS[preset], load_profile("sim")
    for obj in (None, "prism"):
        old = _old_demo_profile(sim, sizes, obj, with_yaw)
        new = demo_profile(sim, sizes, obj, with_yaw=with_yaw)
        want, got = _fields(old), _fields(new)
        expected = {
            f"{dotted}.{key}": value
            for table in (OLD_DEMO_SETTINGS, OLD_DEMO_YAW_SETTINGS if with_yaw else {})
            for dotted, values in table.items()
            for key, value in values.items()
            if not dotted.startswith("family_train.")
        }  # the later table wins, as it did
        for key, value in expected.items():
            assert got[key] == value, f"{key} ({preset}, yaw {with_yaw})"
        differ = sorted(k for k in want if not k.startswith("family_train.") and got[k] != want[k])
        assert not differ, [(k, want[k], got[k]) for k in differ]
        families = (old.controller.refine_family, old.controller.coarse_family)
        for family in families:
            assert train_config_for(new, family) == train_config_for(old, family), family
            changed = {
                k: v for k, v in _fields(train_config_for(new, family)).items() if getattr(new.train, k) != v
            }
            wanted = {
                k: v for k, v in _fields(train_config_for(old, family)).items() if getattr(old.train, k) != v
            }
            assert changed == wanted, family  # the summary's "family_train" entry
        # provenance: the profile is sim.toml plus what the demo put on it, and the hash says so
        assert new.source_path == sim.source_path and new.source_hash != sim.source_hash
        keys = {o.key for o in new.source_overrides}
        assert {"motion.period_s", "train.lr"} <= keys  # from the recipe
        assert ("collect.planar.samples" in keys) == (sizes.planar_samples != sim.collect.planar.samples)
        assert ("scene.object" in keys) == (obj is not None)
        assert all(o.reason for o in new.source_overrides)


def test_the_demo_refuses_a_real_cell_profile():
    real = load_profile("sim").__class__(kind="real")
    with pytest.raises(ConfigError, match="twin only"):
        demo_profile(real, PRESETS["tiny"])


def test_a_missing_p0_on_the_twin_is_taught_from_the_object(tmp_path):
    profile = demo_profile(load_profile("sim"), PRESETS["tiny"])
    p0 = ensure_p0(profile, Paths(data_root=tmp_path), "cube")
    assert p0.method == "from-object" and (tmp_path / "objects" / "cube" / "p0.json").is_file()
    obj = np.array(p0.extra["object_pose_in_base"])
    assert np.allclose(p0.pose[:2], obj[:2], atol=1e-6)
    assert p0.pose[2] == pytest.approx(obj[2] + profile.teach.pregrasp_height_m, abs=1e-6)
    again = ensure_p0(profile, Paths(data_root=tmp_path), "cube")
    assert again.taught_at == p0.taught_at  # kept, not taught again


def test_enclosing_circle_and_sphere_are_the_smallest():
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(12, 3))
    centre, r = min_enclosing_ball(pts[:, :2])
    assert np.all(np.linalg.norm(pts[:, :2] - centre, axis=1) <= r + 1e-6)
    assert sum(np.isclose(np.linalg.norm(pts[:, :2] - centre, axis=1), r, atol=1e-6)) >= 2
    square = np.array([[1.0, 1.0], [-1.0, 1.0], [1.0, -1.0], [-1.0, -1.0], [0.2, 0.1]])
    centre, r = min_enclosing_ball(square)
    assert np.allclose(centre, 0.0, atol=1e-9) and r == pytest.approx(np.sqrt(2))
    stats = convergence_stats({"refine": np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [1.0, 0.0, 4.0]])})
    assert stats["refine"]["circle_xy_radius_mm"] == pytest.approx(1.0)
    assert stats["refine"]["mean_height_mm"] == pytest.approx(2.0)
    assert stats["refine"]["sphere_radius_mm"] <= 2.0 + 1e-6
