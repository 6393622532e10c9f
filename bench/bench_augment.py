"""Augmentation and the exposure-independent input (#16): cost per batch, and what exposure does to the input.

    python bench/bench_augment.py --repeats 30

(a) ms per batch of 64 at 32 and 64 px of each augmentation alone (at the strength in ``STRENGTH``), of
all of them together, of the input normalisation, of libjpeg through cv2 one image at a time (what the
torch JPEG proxy replaces) and, for scale, of one training step (forward + backward + Adam) of the
shipped recipe's network. Median of ``--repeats`` calls, one torch thread.

(b) Exposure: twin frames (160x120, the storage size) of the cube at P0 and around it (the views
tests/test_shipped_models.py uses), scaled by an exposure gain (``np.clip(img * g)``), go through the
one preprocessing path under "dataset" (the shipped cube/cone model's statistics) and "per_image"
normalisation (statistics of the same frames): the mean absolute change of the network input. Then
the shipped cube/cone model's prediction change (it uses "dataset": the baseline per_image is to fix).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from app.config import load_profile
from app.control.collection.labels import correction_to_p0
from app.geometry import pose_to_matrix
from app.kinematics import inverse
from app.learn.augment import Augmentation, _jpeg
from app.learn.inference import PoseCorrector
from app.learn.model import build_model, parse_arch
from app.learn.preprocess import compute_normalisation, images_to_input, normalise_inplace, resize_images
from app.learn.store import load_model
from app.sim import build_twin_cell
from app.workflows.dataset_runs import render_size_px
from app.workflows.paths import Paths
from app.workflows.teach import teach

STRENGTH = {
    "colour": 0.3,
    "brightness": 0.3,
    "contrast": 0.3,
    "gamma": 0.5,
    "hue_deg": 15.0,
    "blur_sigma_px": 1.0,
    "noise_std": 0.03,
    "jpeg_quality": 40,
    "erase_p": 0.5,
    "shift_px": 2,
}
GAINS = (0.5, 0.7, 1.4)
MODEL = Path(__file__).resolve().parents[1] / "models" / "cube" / "cone"
# TCP offsets from P0 in the base frame (m): P0 itself and poses inside the cone family's region
POSES_M = ((0.0, 0.0, 0.0), (0.012, 0.0, 0.0), (0.0, -0.01, 0.04), (-0.008, 0.006, 0.07), (0.012, 0.0, 0.07))


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def cv2_jpeg(batch: torch.Tensor, quality: int) -> torch.Tensor:
    u8 = (batch * 255).round().to(torch.uint8).permute(0, 2, 3, 1).numpy()
    out = []
    for image in u8:
        _, buf = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
        out.append(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])
    return torch.from_numpy(np.ascontiguousarray(np.stack(out))).permute(0, 3, 1, 2).float() / 255


def cost_table(frames: np.ndarray, repeats: int) -> None:
    print("\n(a) ms per batch of 64 (median), one torch thread")
    print(f"| {'step':<44} | 32 px | 64 px |")
    print(f"|{'-' * 46}|-------|-------|")
    batches = {s: resize_images(frames[np.arange(64) % len(frames)], s) for s in (32, 64)}
    t = np.zeros((len(frames), 3))
    norms = {
        (s, k): compute_normalisation(resize_images(frames, s), t, (160, 120), (), k)
        for s in (32, 64)
        for k in ("dataset", "per_image")
    }
    rows: list[tuple[str, dict[int, float]]] = []

    def row(name: str, make) -> None:
        rows.append((name, {s: median_ms(make(s), repeats) for s in (32, 64)}))
        print(f"| {name:<44} | {rows[-1][1][32]:5.2f} | {rows[-1][1][64]:5.2f} |", flush=True)

    for key, value in STRENGTH.items():
        aug = Augmentation(**{key: value})
        row(f"{key} = {value}", lambda s, aug=aug: lambda: aug(batches[s], torch.Generator().manual_seed(0)))
    everything = Augmentation(**STRENGTH)
    row("all of the above", lambda s: lambda: everything(batches[s], torch.Generator().manual_seed(0)))
    row("libjpeg via cv2, per image (quality 40)", lambda s: lambda: cv2_jpeg(batches[s], 40))
    for k in ("dataset", "per_image"):
        row(
            f"input_norm = {k} (normalise_inplace)",
            lambda s, k=k: lambda: normalise_inplace(batches[s].clone(), norms[(s, k)]),
        )
    for s in (32, 64):
        diff = float(
            (Augmentation(jpeg_quality=100)(batches[s], torch.Generator()) - batches[s]).abs().mean()
        )
        print(f"  jpeg proxy at quality 100 vs input, {s} px: {diff * 255:.2f} grey levels", flush=True)
        for q in (40, 80):
            proxy = _jpeg(batches[s], torch.full((64,), q))
            lib = cv2_jpeg(batches[s], q)
            moved_proxy, moved_lib = (float((y - batches[s]).abs().mean()) * 255 for y in (proxy, lib))
            print(
                f"  quality {q}, {s} px: proxy moves pixels {moved_proxy:.2f}, libjpeg {moved_lib:.2f}, "
                f"proxy vs libjpeg {float((proxy - lib).abs().mean()) * 255:.2f} grey levels (mean abs)",
                flush=True,
            )
    torch.manual_seed(0)
    for arch, s in (("paper+coordconv+bn", 32), ("paper+coordconv+bn+yaw", 48), ("paper+rot6d", 64)):
        net = build_model(parse_arch(arch, s)).train()
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)
        x = torch.rand(64, 3, s, s)

        def step(net=net, opt=opt, x=x) -> None:
            t_out, r_out = net(x)
            loss = t_out.square().mean() + r_out.square().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()

        ms = median_ms(step, max(5, repeats // 3))
        print(
            f"  for scale: one training step of {arch} at {s} px: {ms:.1f} ms",
            flush=True,
        )


def put_tcp_at(cell, tcp_pose: np.ndarray) -> np.ndarray:
    """Teleport the arm so its TCP is at ``tcp_pose`` (as tests/test_shipped_models.py does)."""
    t_flange_tcp = pose_to_matrix(np.r_[cell.profile.arm.tcp_offset_m, 0.0, 0.0, 0.0])
    target = pose_to_matrix(tcp_pose) @ np.linalg.inv(t_flange_tcp)
    cell.set_joints(inverse(target, cell.arm.read_state().joints_rad))
    return np.asarray(cell.arm.read_state().tcp_pose_in_base, dtype=float)


def twin_frames() -> tuple[np.ndarray, np.ndarray]:
    """Wrist frames of the twin's cube at P0 (taught from the object, as on a fresh clone) and at poses
    around it inside the cone family's region; with their true corrections to P0 (N, 3)."""
    profile = load_profile("sim")
    cell = build_twin_cell(profile, image_size_px=render_size_px(profile))
    try:
        data_root = Path(tempfile.mkdtemp(prefix="bench-augment-"))
        p0 = teach(
            profile, Paths.of(profile, data_root=data_root), "cube", cell=cell.as_cell(), from_object=True
        ).p0
        frames, truths = [], []
        for offset in POSES_M:
            pose = p0.pose.copy()
            pose[:3] += offset
            tcp = put_tcp_at(cell, pose)
            frames.append(np.asarray(cell.camera.render_now()).copy())
            truths.append(correction_to_p0(tcp, p0.pose)[0])
        return np.stack(frames), np.stack(truths)
    finally:
        cell.close()


def exposure_table(frames: np.ndarray, truths: np.ndarray) -> None:
    loaded = load_model(MODEL)
    shipped = loaded.norm
    size = shipped.input_size_px
    per_image = compute_normalisation(
        resize_images(frames, size), np.zeros((len(frames), 3)), (160, 120), shipped.tool_mask, "per_image"
    )
    print(
        f"\n(b) exposure: {len(frames)} twin frames 160x120, network input {size} px, "
        f"tool mask {shipped.tool_mask}"
    )
    print(
        "| gain | clipped px | input change, dataset | per_image | per_image, no 8-bit rounding "
        "| cube/cone |dt| mm (mean, max) | rot deg (max) |"
    )
    print("|---|---|---|---|---|---|---|")
    corrector = PoseCorrector(loaded)
    base = [corrector.predict(f) for f in frames]
    x_ref = {k: images_to_input(frames, n) for k, n in (("dataset", shipped), ("per_image", per_image))}
    for g in GAINS:
        scaled = np.clip(np.rint(frames.astype(np.float64) * g), 0, 255).astype(np.uint8)
        clipped = float(np.mean(frames.astype(np.float64) * g > 255.0))
        change = {
            k: float((images_to_input(scaled, n) - x_ref[k]).abs().mean())
            for k, n in (("dataset", shipped), ("per_image", per_image))
        }
        # the same gain on the float frames: what is left is clipping alone
        exact = F.interpolate(
            torch.from_numpy(np.clip(frames * g / 255.0, 0.0, 1.0)).float().permute(0, 3, 1, 2),
            size=(size, size),
            mode="area",
        )
        exact_ref = resize_images(frames, size)
        change["float"] = float(
            (normalise_inplace(exact, per_image) - normalise_inplace(exact_ref, per_image)).abs().mean()
        )
        moved = [corrector.predict(f) for f in scaled]
        dt = np.array([np.linalg.norm(m.t_xyz_m - b.t_xyz_m) for m, b in zip(moved, base, strict=True)]) * 1e3
        drot = [
            np.degrees(2 * np.arccos(min(1.0, abs(float(np.dot(m.q_wxyz, b.q_wxyz))))))
            for m, b in zip(moved, base, strict=True)
        ]
        print(
            f"| {g} | {clipped * 100:.1f} % | {change['dataset']:.3f} | {change['per_image']:.4f} | "
            f"{change['float']:.4f} | "
            f"{dt.mean():.2f}, {dt.max():.2f} | {max(drot):.2f} |",
            flush=True,
        )
    err_mm = np.linalg.norm(np.stack([b.t_xyz_m for b in base]) - truths, axis=1) * 1e3
    print(
        f"  at gain 1 the model's error is {err_mm.mean():.2f} mm mean, {err_mm.max():.2f} mm max "
        f"(true |t| up to {np.linalg.norm(truths, axis=1).max() * 1e3:.0f} mm); the input's std is 1"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--exposure-only", action="store_true", help="skip the cost table (a)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"machine: {os.cpu_count()} CPU cores, no GPU, torch {torch.__version__}; load average {load}")
    frames, truths = twin_frames()
    if not args.exposure_only:
        cost_table(frames, args.repeats)
    exposure_table(frames, truths)


if __name__ == "__main__":
    main()
