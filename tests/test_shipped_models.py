"""Every model shipped under models/ loads and, at its object's P0 on the twin, predicts almost no correction.

For each twin object the twin shows that object (``profile_for_object``), P0 is taught from it as on a
fresh clone (``teach(from_object=True)``, what ``ensure_p0`` does when there is no P0 yet), the arm is
put at P0 and the wrist image is rendered at the size collection renders (``render_size_px``: the
storage size, 160x120). Each model of the object, loaded the way the loop loads it
(``load_stage_model``), must then predict a correction near zero.

Measured with the shipped models (translation |t| mm, rotation angle deg):

==========  ===========  ===========  ===========  ===========
object      planar       cone         planar-rot   cone-rot
==========  ===========  ===========  ===========  ===========
cube        0.57, 0.45   1.37, 0.30   1.59, 0.87   1.05, 0.15
cylinder    0.94, 0.12   1.79, 0.38   1.19, 0.61   1.40, 0.03
prism       0.08, 0.29   0.84, 0.11   0.73, 0.81   0.97, 0.05
bottle      0.87, 0.42   0.24, 0.14   2.23, 1.80   1.07, 0.10
==========  ===========  ===========  ===========  ===========

The bounds (5 mm, 5 deg) leave more than twice the largest of them. So that a model answering zero to
everything cannot pass, each one is also shown one pose inside its training region, 12 mm aside of P0
(the cone families 70 mm above it too), and must find the true correction within 8 mm (measured: at
most 1.3 mm for the planar families, 3.5 mm for the cone ones).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path

import numpy as np
import pytest

from app.cell_factory import profile_for_object
from app.control.collection import Family
from app.control.collection.labels import correction_to_p0
from app.control.grasping.models import inference_threads, load_stage_model
from app.geometry import pose_to_matrix
from app.kinematics import inverse
from app.learn.store import META_FILE, ModelStore
from app.sim import OBJECT_NAMES, build_twin_cell
from app.workflows.dataset_runs import render_size_px
from app.workflows.paths import Paths
from app.workflows.teach import teach

MODELS_ROOT = Path(__file__).resolve().parents[1] / "models"
SHIPPED = [(p.parent.parent.name, p.parent.name) for p in sorted(MODELS_ROOT.glob(f"*/*/{META_FILE}"))]
MAX_T_AT_P0_M = 0.005
MAX_ROT_AT_P0_DEG = 5.0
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
def views(sim_profile, tmp_path_factory):
    """Per object: its P0 and the wrist images at P0 and at the two probe poses (with their true
    corrections). One twin per object, closed before the models run."""
    data_root = tmp_path_factory.mktemp("shipped_models_p0")
    out = {}
    for name in sorted({obj for obj, _ in SHIPPED}):
        profile = profile_for_object(sim_profile, name)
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
        out[name] = (profile, at_p0, probes)
    return out


def test_the_store_ships_a_model_for_every_twin_object():
    assert {obj for obj, _ in SHIPPED} == set(OBJECT_NAMES)
    listed = {(m["object"], m["family"]) for m in ModelStore(MODELS_ROOT).list_models()}
    assert listed == set(SHIPPED)
    for _, family in SHIPPED:
        Family.parse(family)  # every folder is a family the controller knows


@pytest.mark.parametrize(("name", "family"), SHIPPED, ids=[f"{o}-{f}" for o, f in SHIPPED])
def test_a_shipped_model_predicts_almost_nothing_at_p0(views, name, family):
    profile, at_p0, probes = views[name]
    with inference_threads(profile.controller.inference_threads):  # as the loop runs it (1 thread)
        model = load_stage_model(ModelStore(MODELS_ROOT), name, family, profile.controller)
        correction = model.predict(at_p0)
        probe_image, truth = probes["cone" if Family.parse(family).is_cone else "planar"]
        probe = model.predict(probe_image)
    t_m = np.asarray(correction.t_xyz_m, dtype=float)
    assert np.all(np.isfinite(t_m)) and np.all(np.isfinite(correction.q_wxyz))
    assert np.linalg.norm(t_m) < MAX_T_AT_P0_M, f"{name}/{family} at P0: t = {np.round(t_m * 1e3, 2)} mm"
    angle = rotation_angle_deg(correction.q_wxyz)
    assert angle < MAX_ROT_AT_P0_DEG, f"{name}/{family} at P0: rotation {angle:.2f} deg"
    # it does see: a pose inside its training region gets roughly its true correction
    error = float(np.linalg.norm(np.asarray(probe.t_xyz_m) - truth))
    assert error < MAX_PROBE_ERROR_M, (
        f"{name}/{family} {PROBE_ASIDE_M * 1e3:.0f} mm aside: {error * 1e3:.1f} mm"
    )
