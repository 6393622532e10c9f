"""Every model shipped under models/ loads and, at its object's P0 on the twin, predicts a small correction.

For each twin object the twin shows that object (``profile_for_object``) in the look the model was
trained in, P0 is taught from it as on a fresh clone (``teach(from_object=True)``), the arm is put at P0
and the wrist image is rendered at the storage size (160x120). Each model, loaded the way the loop loads
it (``load_stage_model``), must then predict a small correction; and, so that a model answering zero to
everything cannot pass, one pose inside its training region, 12 mm aside of P0 (the cone families 70 mm
above it too), must get closer to its true correction than zero is.

Two recipes are shipped (README, bench/RESULTS.md):
- planar and cone (#16, profiles/demo-recipe.toml), and the cube's, cylinder's and bottle's planar-rot
  and cone-rot (with profiles/demo-recipe-yaw.toml, +-45 deg; the cube's yaw modulo 90 deg): trained in
  bench-paper's look with a new randomised scene per segment, the coarse families over the whole
  region the paper's placement needs (a 417 mm square);
- the other objects' planar-rot and cone-rot (the earlier recipe): the sim profile's studio look,
  +-25 mm, +-30 deg.

Measured (|t| at P0 mm, rotation at P0 deg, probe error mm):

==========  ================  ================  ================  ================
object      planar            cone              planar-rot        cone-rot
==========  ================  ================  ================  ================
cube        2.84, 0.07, 3.1   5.79, 0.01, 50.3  2.20, 3.56, 1.8   7.80, 0.03, 42.0
cylinder    2.27, 0.02, 3.6   8.12, 0.02, 52.2  2.81, 1.17, 3.1   2.52, 0.28, 41.0
prism       3.51, 0.07, 4.2   5.44, 0.01, 55.6  0.73, 0.81, -     0.97, 0.05, -
bottle      2.95, 0.12, 1.9   3.38, 0.14, 54.3  1.98, 4.94, 3.9   4.65, 0.39, 53.8
==========  ================  ================  ================  ================

(The rotation families of the cube, cylinder and bottle: measured 2026-12-25.) The wide-region coarse
models are coarse: 41-56 mm off at the probe (71 mm from P0), as their validation error (44-53 mm mean)
says; the closed loop still grasps because it corrects again as it descends and the planar model
finishes (bench/RESULTS.md). Bounds: at P0 5 mm (a wide-region coarse model 12 mm), 5 deg (a round
object 15); the probe within 8 mm (the others), 0.85 x the true correction (a wide-region coarse model).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path

import numpy as np
import pytest

from app.cell_factory import profile_for_object
from app.config import load_profile
from app.control.collection import Family
from app.control.collection.labels import correction_to_p0
from app.control.grasping.models import inference_threads, load_stage_model
from app.geometry import pose_to_matrix
from app.kinematics import inverse
from app.learn.store import META_FILE, ModelStore
from app.sim import OBJECT_NAMES, build_twin_cell
from app.sim.scene_objects import object_spec
from app.workflows.dataset_runs import render_size_px
from app.workflows.paths import Paths
from app.workflows.teach import teach

MODELS_ROOT = Path(__file__).resolve().parents[1] / "models"
SHIPPED = [(p.parent.parent.name, p.parent.name) for p in sorted(MODELS_ROOT.glob(f"*/*/{META_FILE}"))]
# the models of the recipe (#16: bench-paper's look, randomised, the coarse family over the wide region);
# the others are the earlier recipe's (the studio look of sim, +-25 mm)
RECIPE = {(o, f) for o, f in SHIPPED if f in ("planar", "cone") or o in ("cube", "cylinder", "bottle")}
MAX_T_AT_P0_M = {"planar": 0.005, "cone": 0.012, "planar-rot": 0.005, "cone-rot": 0.005}
MAX_T_AT_P0_WIDE_CONE_M = 0.012


def condition(name: str, family: str) -> str:
    """The look the model was trained in."""
    return "bench-paper" if (name, family) in RECIPE else "sim"


def wide_cone(name: str, family: str) -> bool:
    """A coarse model over the paper's whole placement region (417 mm), not +-25 mm."""
    return (name, family) in RECIPE and Family.parse(family).is_cone


MAX_ROT_AT_P0_DEG = 5.0
# a round object looks and grasps the same at any turn: its yaw is unseen, a rotation model's answer
# for it arbitrary within its training range, and harmless; this bound only catches a broken one
MAX_ROT_AT_P0_ROUND_DEG = 15.0
MAX_CONE_PROBE_SHARE = 0.85  # the wide-region cone: closer to the truth than answering zero
PROBE_ASIDE_M = 0.012  # base x (the tool's x at P0)
PROBE_ABOVE_CONE_M = 0.07
MAX_PROBE_ERROR_M = 0.008


def rotation_angle_deg(q_wxyz: np.ndarray) -> float:
    return float(np.degrees(2.0 * np.arccos(min(1.0, abs(float(q_wxyz[0]))))))


def put_tcp_at(cell, tcp_pose: np.ndarray) -> np.ndarray:
    """Teleport the arm so its TCP is at ``tcp_pose``; the TCP pose it reached."""
    t_flange_tcp = pose_to_matrix(np.r_[cell.profile.arm.tcp_offset_m, 0.0, 0.0, 0.0])
    target = pose_to_matrix(tcp_pose) @ np.linalg.inv(t_flange_tcp)
    cell.set_joints(inverse(target, cell.arm.read_state().joints_rad))
    return np.asarray(cell.arm.read_state().tcp_pose_in_base, dtype=float)


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    """Per object: its P0 and the wrist images at P0 and at the two probe poses (with their true
    corrections). One twin per object, closed before the models run."""
    data_root = tmp_path_factory.mktemp("shipped_models_p0")
    out = {}
    for name, look in sorted({(obj, condition(obj, family)) for obj, family in SHIPPED}):
        profile = profile_for_object(load_profile(look), name)
        cell = build_twin_cell(profile, image_size_px=render_size_px(profile))
        try:
            p0 = teach(profile, Paths.of(profile, data_root=data_root), name, cell=cell.as_cell(),
                       from_object=True).p0  # fmt: skip
            reached = put_tcp_at(cell, p0.pose)
            assert np.allclose(reached[:3], p0.pose[:3], atol=2e-4), "the arm did not reach P0"
            at_p0 = cell.camera.render_now()
            probes = {}
            for key, above in (("planar", 0.0), ("cone", PROBE_ABOVE_CONE_M)):
                pose = p0.pose.copy()
                pose[:3] += (PROBE_ASIDE_M, 0.0, above)
                tcp = put_tcp_at(cell, pose)
                probes[key] = (cell.camera.render_now(), correction_to_p0(tcp, p0.pose)[0])
        finally:
            cell.close()
        out[name, look] = (profile, at_p0, probes)
    return out


def test_the_store_ships_a_model_for_every_twin_object():
    assert {obj for obj, _ in SHIPPED} == set(OBJECT_NAMES)
    listed = {(m["object"], m["family"]) for m in ModelStore(MODELS_ROOT).list_models()}
    assert listed == set(SHIPPED)
    for _, family in SHIPPED:
        Family.parse(family)  # every folder is a family the controller knows


@pytest.mark.parametrize(("name", "family"), SHIPPED, ids=[f"{o}-{f}" for o, f in SHIPPED])
def test_a_shipped_model_predicts_almost_nothing_at_p0(views, name, family):
    profile, at_p0, probes = views[name, condition(name, family)]
    with inference_threads(profile.controller.inference_threads):  # as the loop runs it (1 thread)
        model = load_stage_model(ModelStore(MODELS_ROOT), name, family, profile.controller)
        correction = model.predict(at_p0)
        probe_image, truth = probes["cone" if Family.parse(family).is_cone else "planar"]
        probe = model.predict(probe_image)
    t_m = np.asarray(correction.t_xyz_m, dtype=float)
    assert np.all(np.isfinite(t_m)) and np.all(np.isfinite(correction.q_wxyz))
    bound_at_p0 = MAX_T_AT_P0_WIDE_CONE_M if wide_cone(name, family) else MAX_T_AT_P0_M[family]
    assert np.linalg.norm(t_m) < bound_at_p0, f"{name}/{family} at P0: t = {np.round(t_m * 1e3, 2)} mm"
    angle = rotation_angle_deg(correction.q_wxyz)
    round_object = object_spec(name).grasp_yaw_symmetry_deg == 0
    assert angle < (MAX_ROT_AT_P0_ROUND_DEG if round_object else MAX_ROT_AT_P0_DEG), (
        f"{name}/{family} at P0: rotation {angle:.2f} deg"
    )
    # it does see: a pose inside its training region gets roughly its true correction
    error = float(np.linalg.norm(np.asarray(probe.t_xyz_m) - truth))
    wide = wide_cone(name, family)
    bound = MAX_CONE_PROBE_SHARE * float(np.linalg.norm(truth)) if wide else MAX_PROBE_ERROR_M
    assert error < bound, f"{name}/{family} {PROBE_ASIDE_M * 1e3:.0f} mm aside: {error * 1e3:.1f} mm"
