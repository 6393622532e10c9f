"""Profile validation: every error names the file, the key, the value and what is allowed."""

import dataclasses
from pathlib import Path

import pytest

from app.config import load_profile, resolve_profile_path
from app.errors import ConfigError


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "p.toml"
    path.write_text(text)
    return path


def test_default_profile_loads_with_hash():
    profile = load_profile("sim")
    assert profile.kind == "sim"
    assert profile.source_path.endswith("profiles/sim.toml")
    assert len(profile.source_hash) == 16


def test_every_shipped_profile_loads():
    for path in sorted((Path(__file__).parents[1] / "profiles").glob("*.toml")):
        assert load_profile(path).name


def test_unknown_key_names_file_key_value_and_allowed(tmp_path):
    path = write(tmp_path, "[arm]\nspeeed = 3\n")
    with pytest.raises(ConfigError) as err:
        load_profile(path)
    msg = str(err.value)
    assert str(path) in msg and "'arm.speeed'" in msg and "3" in msg and "allowed keys" in msg
    assert "tcp_offset_m" in msg


def test_unknown_section(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown key 'armm'"):
        load_profile(write(tmp_path, '[armm]\nhost = "x"\n'))


def test_wrong_type(tmp_path):
    path = write(tmp_path, '[gripper]\nport = "502"\n')
    with pytest.raises(ConfigError) as err:
        load_profile(path)
    msg = str(err.value)
    assert "gripper.port" in msg and "'502'" in msg and "expected int" in msg and str(path) in msg


def test_bool_is_not_a_number(tmp_path):
    with pytest.raises(ConfigError, match="wrong type"):
        load_profile(write(tmp_path, "[motion]\nmax_speed_mps = true\n"))


def test_out_of_range(tmp_path):
    path = write(tmp_path, "[gripper]\ngrip_force_n = 500\n")
    with pytest.raises(ConfigError) as err:
        load_profile(path)
    msg = str(err.value)
    assert "gripper.grip_force_n" in msg and "500" in msg and "allowed [1.0, 120.0]" in msg


def test_bad_choice(tmp_path):
    with pytest.raises(ConfigError, match=r"kind = 'robot' is not allowed: choose one of 'sim', 'real'"):
        load_profile(write(tmp_path, 'kind = "robot"\n'))


def test_vector_length_and_items(tmp_path):
    with pytest.raises(ConfigError, match=r"arm.tcp_offset_m = \[0.0, 0.2\] must have exactly 3 items"):
        load_profile(write(tmp_path, "[arm]\ntcp_offset_m = [0.0, 0.2]\n"))
    with pytest.raises(ConfigError, match="must be a list of float"):
        load_profile(write(tmp_path, '[arm]\ntcp_offset_m = [0.0, "a", 0.2]\n'))


def test_tool_mask_rectangles(tmp_path):
    ok = load_profile(write(tmp_path, "[train]\ntool_mask = [0, 0.7, 0.25, 1, 0.75, 0.7, 1, 1]\n"))
    assert ok.train.tool_mask == (0.0, 0.7, 0.25, 1.0, 0.75, 0.7, 1.0, 1.0)
    with pytest.raises(ConfigError, match="has 5 numbers: give 4 per rectangle"):
        load_profile(write(tmp_path, "[train]\ntool_mask = [0, 0.7, 0.25, 1, 0.5]\n"))
    with pytest.raises(ConfigError, match=r"rectangle 1 = \[0.3, 0.7, 0.2, 1.0\] is empty: x0 < x1"):
        load_profile(write(tmp_path, "[train]\ntool_mask = [0.3, 0.7, 0.2, 1.0]\n"))
    with pytest.raises(ConfigError, match=r"out of range: allowed \[0.0, 1.0\]"):
        load_profile(write(tmp_path, "[train]\ntool_mask = [0, 0.7, 0.25, 1.5]\n"))


def test_section_must_be_table(tmp_path):
    with pytest.raises(ConfigError, match="must be a table"):
        load_profile(write(tmp_path, "arm = 3\n"))


def test_invalid_toml_names_file(tmp_path):
    path = write(tmp_path, "[arm\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_profile(path)


def test_unknown_profile_name_lists_choices():
    with pytest.raises(ConfigError) as err:
        resolve_profile_path("nope")
    assert "no profile named 'nope'" in str(err.value) and "sim" in str(err.value)


def test_missing_profile_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        resolve_profile_path(tmp_path / "missing.toml")


def test_a_profile_extends_another_key_by_key(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text('name = "base"\nkind = "sim"\n[controller]\nlift_m = 0.07\nhold_s = 0.2\n')
    child = write(tmp_path, 'extends = "base.toml"\nname = "child"\n[controller]\nhold_s = 0.9\n')
    profile = load_profile(child)
    assert profile.name == "child" and profile.kind == "sim"
    assert (profile.controller.lift_m, profile.controller.hold_s) == (0.07, 0.9)  # one key changed
    before = profile.source_hash
    base.write_text(base.read_text().replace("0.07", "0.06"))
    assert load_profile(child).source_hash != before  # the base's content is part of the hash
    base.write_text('extends = "p.toml"\n')
    with pytest.raises(ConfigError, match="extends makes a cycle"):
        load_profile(child)
    with pytest.raises(ConfigError, match="must be a profile name"):
        load_profile(write(tmp_path, "extends = 3\n"))
    assert load_profile("emulated").controller == load_profile("sim").controller  # extends = "sim"


def test_a_family_train_table_changes_train_keys_for_that_family_only(tmp_path):
    from app.config.schema import train_config_for

    text = "[train]\nlr = 0.001\ninput_size_px = 32\n"
    text += "[family_train.cone_rot]\ninput_size_px = 48\nema_decay = 0.99\n"
    profile = load_profile(write(tmp_path, text))
    cone_rot = train_config_for(profile, "cone-rot")
    assert (cone_rot.input_size_px, cone_rot.ema_decay, cone_rot.lr) == (48, 0.99, 0.001)  # lr from [train]
    assert train_config_for(profile, "cone") == profile.train == train_config_for(profile, None)
    assert train_config_for(profile, "synthetic") == profile.train  # no table for it: [train] as it is
    with pytest.raises(ConfigError, match=r"family_train\.cone_rot\.input_size_px = 4 .*allowed \[16, 512\]"):
        load_profile(write(tmp_path, "[family_train.cone_rot]\ninput_size_px = 4\n"))
    with pytest.raises(
        ConfigError, match=r"unknown key 'family_train\.conerot'.*allowed keys here: cone, cone_rot"
    ):
        load_profile(write(tmp_path, "[family_train.conerot]\nlr = 0.01\n"))
    with pytest.raises(ConfigError, match=r"family_train\.planar\.arch = 3 has the wrong type"):
        load_profile(write(tmp_path, "[family_train.planar]\narch = 3\n"))


def test_with_overrides_applies_validated_values_and_records_them():
    profile = load_profile("sim")
    changes = {"scene": {"object": "prism"}, "collect.planar": {"samples": 300}}
    over = profile.with_overrides(changes, reason="a test's sizes")
    assert (over.scene.object, over.collect.planar.samples) == ("prism", 300)
    assert (profile.scene.object, profile.collect.planar.samples) == ("cube", 2000)  # a new profile
    assert [(o.key, o.value, o.reason) for o in over.source_overrides] == [
        ("scene.object", "prism", "a test's sizes"),
        ("collect.planar.samples", 300, "a test's sizes"),
    ]
    assert over.source_overrides[0].to_json() == {
        "key": "scene.object",
        "value": "prism",
        "reason": "a test's sizes",
    }
    # the hash covers the files and the overrides: not the file's any more, the same for the same values
    assert over.source_path == profile.source_path and len(over.source_hash) == 16
    assert over.source_hash != profile.source_hash
    assert profile.with_overrides(changes, reason="another reason").source_hash == over.source_hash
    one_by_one = profile.with_overrides({"scene": {"object": "prism"}}, reason="a").with_overrides(
        {"collect.planar": {"samples": 300}}, reason="b"
    )
    assert one_by_one.source_hash == over.source_hash
    assert profile.with_overrides({"collect.planar": {"samples": 301}}, reason="x").source_hash != (
        profile.with_overrides({"collect.planar": {"samples": 300}}, reason="x").source_hash
    )
    # a value the profile already has changes nothing, and is not recorded
    assert profile.with_overrides({"scene": {"object": "cube"}}, reason="same") is profile
    # values from code in TOML's shapes or Python's; nested tables as dotted sections or nested tables
    masked = profile.with_overrides(
        {"train": {"tool_mask": (0.0, 0.5, 0.5, 1.0)}, "sim": {"clock": "realtime"}}, "t"
    )
    assert masked.train.tool_mask == (0.0, 0.5, 0.5, 1.0) and masked.sim.clock == "realtime"
    nested = profile.with_overrides(
        {"collect": {"planar": {"samples": 300}}, "scene": {"object": "prism"}}, "n"
    )
    assert nested == over and nested.source_hash == over.source_hash


def test_with_overrides_reaches_family_train_tables():
    from app.config.schema import train_config_for

    profile = load_profile("sim").with_overrides({"family_train.cone_rot": {"input_size_px": 48}}, reason="t")
    assert train_config_for(profile, "cone-rot").input_size_px == 48
    assert train_config_for(profile, "cone").input_size_px == profile.train.input_size_px
    assert [o.key for o in profile.source_overrides] == ["family_train.cone_rot.input_size_px"]


def test_with_overrides_out_of_range_names_section_key_value_range_and_reason():
    profile = load_profile("sim")
    with pytest.raises(ConfigError) as err:
        profile.with_overrides({"collect.planar": {"samples": 0}}, reason="demo preset 'tiny'")
    msg = str(err.value)
    assert "collect.planar.samples = 0 is out of range: allowed [1, 10000000]" in msg
    assert "demo preset 'tiny'" in msg
    with pytest.raises(
        ConfigError, match=r"gripper\.grip_force_n = 500 is out of range: allowed \[1\.0, 120\.0\]"
    ):
        profile.with_overrides({"gripper": {"grip_force_n": 500}}, reason="t")
    with pytest.raises(ConfigError, match=r"scene\.object = 'mug' is not allowed: choose one of 'cube'"):
        profile.with_overrides({"scene": {"object": "mug"}}, reason="t")
    with pytest.raises(ConfigError, match=r"motion\.period_s = 'fast' has the wrong type: expected float"):
        profile.with_overrides({"motion": {"period_s": "fast"}}, reason="t")
    with pytest.raises(ConfigError, match=r"train\.tool_mask = \[0\.0, 0\.5\] has 2 numbers"):
        profile.with_overrides({"train": {"tool_mask": (0.0, 0.5)}}, reason="t")


def test_with_overrides_refuses_unknown_keys_and_sections():
    profile = load_profile("sim")
    with pytest.raises(ConfigError) as err:
        profile.with_overrides({"scene": {"objekt": "prism"}}, reason="t")
    msg = str(err.value)
    assert "unknown key 'scene.objekt'" in msg and "'prism'" in msg and "allowed keys here:" in msg
    assert "object_xy_m" in msg
    with pytest.raises(ConfigError, match=r"unknown section 'scen'; sections here: arm, camera"):
        profile.with_overrides({"scen": {"object": "prism"}}, reason="t")
    with pytest.raises(
        ConfigError, match=r"unknown section 'collect\.plan' in \[collect\]; sections here: cone"
    ):
        profile.with_overrides({"collect.plan": {"samples": 3}}, reason="t")
    with pytest.raises(ConfigError, match="unknown section 'source_hash'"):
        profile.with_overrides({"source_hash": {"x": 1}}, reason="t")  # provenance is not a table
    with pytest.raises(ConfigError, match="need a reason"):
        profile.with_overrides({"scene": {"object": "prism"}}, reason=" ")
    with pytest.raises(ConfigError, match=r"\[scene\] must be a table"):
        profile.with_overrides({"scene": "prism"}, reason="t")


def test_the_workflows_change_profiles_through_with_overrides():
    """The object a command names, the collection's control period and the UI's wall clock are recorded
    overrides: the hash a dataset or a trial log records is no longer the bare file's."""
    from app.cell_factory import profile_for_object
    from app.ui.cellbuild import realtime_profile
    from app.workflows.dataset_runs import collection_profile

    sim = load_profile("sim")
    cases = {
        ("scene.object",): profile_for_object(sim, "prism"),
        ("camera.fps", "motion.period_s"): collection_profile(sim),  # collect.camera_fps, the fast clock
        ("sim.clock",): realtime_profile(sim),
    }
    for keys, profile in cases.items():
        assert tuple(o.key for o in profile.source_overrides) == keys
        assert profile.source_hash != sim.source_hash
    assert collection_profile(sim).camera.fps == sim.collect.camera_fps < sim.camera.fps
    assert (
        collection_profile(sim).source_hash == collection_profile(load_profile("sim")).source_hash
    )  # resumable
    assert profile_for_object(sim, "cube") is sim


def test_profile_tables_reads_one_files_own_tables(tmp_path):
    from app.config.loader import profile_tables

    base = tmp_path / "base.toml"
    base.write_text('name = "base"\n[controller]\nlift_m = 0.07\n')
    child = write(tmp_path, 'extends = "base.toml"\nname = "c"\n[collect]\ntransit_speed_mps = 0.1\n'
                  "[collect.planar]\nrows = 3\n[train]\ntool_mask = [0, 0.5, 0.5, 1]\n")  # fmt: skip
    assert profile_tables(child) == {
        "collect": {"transit_speed_mps": 0.1},
        "collect.planar": {"rows": 3},
        "train": {"tool_mask": [0, 0.5, 0.5, 1]},
    }
    with pytest.raises(ConfigError, match=r"p\.toml: collect\.planar\.rows = 1 is out of range"):
        profile_tables(write(tmp_path, "[collect.planar]\nrows = 1\n"))  # validated as a profile first


def test_with_overrides_keeps_every_other_value_of_every_shipped_profile():
    for path in sorted((Path(__file__).parents[1] / "profiles").glob("*.toml")):
        profile = load_profile(path)
        over = profile.with_overrides({"scene": {"seed": 7}}, reason="t")
        assert over.scene == dataclasses.replace(profile.scene, seed=7), path.name
        assert dataclasses.replace(over, scene=profile.scene, source_hash="", source_overrides=()) == (
            dataclasses.replace(profile, source_hash="")
        ), path.name


def test_a_profile_pickles_whole_with_its_family_train_tables():
    """The servo process receives a whole profile: every section class, TrainOverrides (made with
    make_dataclass) included, is found by pickle under its ``__module__``."""
    import pickle

    from app.config.schema import TrainOverrides

    profile = load_profile("sim")
    assert pickle.loads(pickle.dumps(profile)) == load_profile("sim")
    assert type(profile.family_train.cone_rot) is TrainOverrides
    assert pickle.loads(pickle.dumps(profile.family_train.cone_rot)) == profile.family_train.cone_rot
