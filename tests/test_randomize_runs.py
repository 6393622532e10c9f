"""Randomised scenes inside runs: ``randomize.per = "segment"`` gives each collection segment its own
scene, the same ones again for the same seed (a resumed or repeated run), other ones for another seed;
``per = "trial"`` draws each trial's scene from (batch seed, index)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest
from helpers_collect_kill import write_profile

from app.cell_factory import guard_cell
from app.config import load_profile
from app.control.collection.collect import collect
from app.control.p0 import make_p0, pregrasp_pose_above
from app.control.scenes import scene_index
from app.dataset import open_dataset
from app.sim import build_twin_cell
from app.workflows.dataset_runs import collection_profile, open_writer, render_size_px

SAMPLES = 60


@pytest.fixture(scope="module")
def profile(tmp_path_factory):
    return collection_profile(load_profile(write_profile(tmp_path_factory.mktemp("profile"))))


def collect_planar(profile, folder, seed=0):
    cell = build_twin_cell(profile, image_size_px=render_size_px(profile))
    pose = pregrasp_pose_above(cell.object_pose_in_base(), profile.teach.pregrasp_height_m)
    p0 = make_p0("cube", pose, 0.12, 90.0)
    writer = open_writer(profile, p0, "planar", SAMPLES, seed, folder, folder.parent, "sim")
    try:
        collect(guard_cell(cell, profile), profile, p0, "planar", SAMPLES, writer)
    finally:
        writer.close(end=True)
        cell.close()
    return open_dataset(folder)


def segment_means(ds) -> dict[int, np.ndarray]:
    images = ds.images().astype(float)
    return {
        int(s): images[ds.labels["segment"] == s].mean(axis=(0, 1, 2))
        for s in np.unique(ds.labels["segment"])
    }


def test_each_segment_shows_its_own_scene_and_the_same_seed_the_same_scenes(profile, tmp_path):
    per_segment = profile.with_overrides({"randomize": {"per": "segment", "seed": 5}}, "test")
    a = collect_planar(per_segment, tmp_path / "a")
    b = collect_planar(per_segment, tmp_path / "b")
    plain = collect_planar(profile, tmp_path / "plain")
    assert np.array_equal(a.images(), b.images())  # same seed, same scenes, same frames
    means = segment_means(a)
    assert len(means) >= 2
    colours = np.array(list(means.values()))
    plain_colours = np.array(list(segment_means(plain).values()))
    # the plain scene's segments differ only by the view; the drawn scenes by their lights and table too
    assert np.ptp(colours, axis=0).max() > 3 * np.ptp(plain_colours, axis=0).max() + 1.0
    other = collect_planar(per_segment.with_overrides({"randomize": {"seed": 6}}, "test"), tmp_path / "c")
    assert not np.array_equal(other.images(), a.images())


def test_scene_indices_are_one_stream_per_seed():
    assert scene_index(0, 3) == 3 and scene_index(2, 3) == 2_000_003
    assert len({scene_index(s, i) for s in range(3) for i in range(1000)}) == 3000


def test_a_stopped_randomised_collection_resumes_with_the_same_scenes(profile, tmp_path):
    """Scene k of a segment follows from (randomize.seed, dataset seed, segment id) alone, so the segments
    after a stop show the scenes an uninterrupted run shows (the frames' instants may differ slightly)."""
    import threading

    from app.workflows.dataset_runs import resume_writer

    per_segment = profile.with_overrides({"randomize": {"per": "segment", "seed": 5}}, "test")
    whole = segment_means(collect_planar(per_segment, tmp_path / "whole"))

    cell = build_twin_cell(per_segment, image_size_px=render_size_px(per_segment))
    pose = pregrasp_pose_above(cell.object_pose_in_base(), per_segment.teach.pregrasp_height_m)
    p0 = make_p0("cube", pose, 0.12, 90.0)
    folder = tmp_path / "stopped"
    writer = open_writer(per_segment, p0, "planar", SAMPLES, 0, folder, folder.parent, "sim")
    stop = threading.Event()
    try:
        collect(guard_cell(cell, per_segment, stop), per_segment, p0, "planar", SAMPLES, writer,
                lambda p: stop.set() if p.samples >= SAMPLES // 3 else None, stop)  # fmt: skip
    finally:
        writer.close(end=False)
        cell.close()
    stopped_at = int(open_dataset(folder).labels["segment"].max())
    cell = build_twin_cell(per_segment, image_size_px=render_size_px(per_segment))  # as after a restart
    writer = resume_writer(per_segment, p0, folder, "planar", SAMPLES)
    try:
        collect(guard_cell(cell, per_segment), per_segment, p0, "planar", SAMPLES, writer)
    finally:
        writer.close(end=True)
        cell.close()
    resumed = segment_means(open_dataset(folder))
    later = [s for s in resumed if s > stopped_at and s in whole]
    assert later, (stopped_at, sorted(resumed))
    for s in later:  # the same scene: the same colours, within what a slightly other instant changes
        assert np.abs(resumed[s] - whole[s]).max() < 1.5, (s, resumed[s], whole[s])
    spread = np.ptp(np.array([whole[s] for s in whole]), axis=0).max()
    assert spread > 5.0  # while different scenes differ far more
