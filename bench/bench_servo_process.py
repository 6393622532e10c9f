"""Servo-loop timing with vision running beside it: in one process vs the servo process (#17).

Against the UR emulator (its own process, kinematic backend) through the real ur_rtde client, the
parent streams a slow 2 cm circle at 500 Hz while, in the same interpreter, the twin's wrist camera
streams 640 x 480 frames at 30 fps and a shipped model runs inference on the newest frame at 30 Hz.

- ``inprocess``: the UR5e driver in the parent; periods measured between ``wait_period`` returns.
- ``process``: ``arm.servo_process = true``; the periods are the servo process's own (its stats).
- ``twin-inprocess`` / ``twin-process``: the same on the real-time twin (no emulator): its own wrist
  camera streams 640 x 480 at 30 fps and the model infers on it; in ``twin-process`` the physics and the
  servo loop run in the servo process (app/control/rt/twin_cell.py), in ``twin-inprocess`` in this
  interpreter.

    python bench/bench_servo_process.py --seconds 60 [--modes inprocess,process,twin-inprocess,twin-process]
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2
import numpy as np
from common import StealMeter, machine_line

from app.cell_factory import build_twin, guard_arm
from app.config import load_profile
from app.hw.ur5e import UR5eArm
from app.learn.inference import predict_stored
from app.learn.store import load_model
from app.sim import build_twin_cell
from app.sim.emulators.ur_launch import UREmulatorProcess

ROOT = Path(__file__).resolve().parents[1]


VISION_CAMERA = {"width_px": 640, "height_px": 480, "fps": 30.0}


class Vision:
    """The parent's other work: a twin's wrist camera streaming and inference at 30 Hz, in a thread."""

    def __init__(self, cell) -> None:
        self.cell = cell
        self.model = load_model(ROOT / "models" / "cube" / "cone")
        self.stop = threading.Event()
        self.inferences = 0
        self.thread = threading.Thread(target=self._infer, daemon=True)

    @classmethod
    def standalone(cls) -> Vision:
        profile = load_profile("sim").with_overrides(
            {"sim": {"clock": "realtime"}, "camera": VISION_CAMERA},
            reason="bench: a 640 x 480 camera at 30 fps",
        )
        return cls(build_twin_cell(profile))

    def start(self) -> None:
        self.cell.camera.set_streaming(True)
        self.thread.start()

    def _infer(self) -> None:
        size = (160, 120)
        while not self.stop.wait(1 / 30):
            frame = self.cell.camera.latest()
            if frame is not None:
                predict_stored(self.model, cv2.resize(frame.image, size)[None])
                self.inferences += 1

    def close(self, cell_too: bool = True) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        if cell_too:
            self.cell.close()


def circle(centre: np.ndarray, k: int, period: float) -> np.ndarray:
    angle = 2 * np.pi * 0.25 * k * period  # a quarter turn per second: 0.03 m/s
    target = centre.copy()
    target[0] += 0.02 * (np.cos(angle) - 1.0)
    target[1] += 0.02 * np.sin(angle)
    return target


def run(mode: str, host: str, seconds: float, with_vision: bool) -> dict:
    twin_vision = None
    in_child = mode in ("process", "twin-process")
    if mode.startswith("twin"):
        profile = load_profile("sim").with_overrides(
            {"sim": {"clock": "realtime"}, "arm": {"servo_process": in_child}, "camera": VISION_CAMERA},
            reason="bench: the twin with a 640 x 480 camera at 30 fps",
        )
        twin = build_twin(profile)
        driver = twin.arm
        if with_vision:
            twin_vision = Vision(twin)
            twin_vision.start()
    else:
        twin = None
        profile = load_profile("emulated").with_overrides(
            {"arm": {"host": host, "servo_process": in_child}}, reason="bench"
        )
        if in_child:
            from app.control.rt import ServoLink

            driver = ServoLink(profile).start()
        else:
            driver = UR5eArm(profile.arm, profile.motion, stale_after_cycles=10_000)
            driver.connect()
    guard = guard_arm(driver, profile)
    try:
        period = guard.period_s
        centre = guard.read_state().tcp_pose_in_base.copy()
        n = int(seconds / period)
        if in_child:
            driver.reset_stats()
        stamps = np.empty(n)
        for k in range(n):
            guard.cycle_state()
            guard.servo(circle(centre, k + 1, period))
            guard.wait_period()
            stamps[k] = time.perf_counter()
        guard.stop()
        late = np.diff(stamps) - period
        parent = {
            "p99_error_ms": float(np.percentile(np.abs(late), 99) * 1e3),
            "max_late_ms": float(late.max() * 1e3),
            "late_over_5ms": int((late > 5e-3).sum()),
        }
        if in_child:
            s = driver.stats()
            loop = {
                "p99_error_ms": s.p99_error_s * 1e3, "max_late_ms": s.max_late_s * 1e3,
                "late_over_1ms": s.late_over_1ms, "late_over_5ms": s.late_over_5ms, "cycles": s.cycles,
                "realtime": driver.realtime_note or "SCHED_FIFO granted",
                "worst": {k: round(v * 1e3, 2) for k, v in s.worst_call_s.items()},
            }  # fmt: skip
        else:
            loop = {**parent, "late_over_1ms": int((late > 1e-3).sum()), "cycles": n}
        inferences = 0 if twin_vision is None else twin_vision.inferences
        return {"mode": mode, "servo_loop": loop, "parent_loop": parent, "inferences": inferences}
    finally:
        if twin_vision is not None:
            twin_vision.close(cell_too=False)
        (twin or driver).close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--modes", default="inprocess,process")
    parser.add_argument("--no-vision", action="store_true", help="the servo loop alone")
    parser.add_argument("--emulator-normal-priority", action="store_true", help="do not raise the emulator's")
    args = parser.parse_args()
    print(machine_line())
    modes = args.modes.split(",")
    ur_modes = [mode for mode in modes if not mode.startswith("twin")]
    emulator = UREmulatorProcess("127.0.0.2", backend="kinematic", unlock_delay_s=0.0).start()
    if not args.emulator_normal_priority:
        # the real controller is a machine of its own: here the emulator shares the two cores, so it gets
        # real-time priority too, lest its own delays be counted as the servo loop's
        try:
            os.sched_setscheduler(emulator.pid, os.SCHED_FIFO, os.sched_param(70))
        except (PermissionError, OSError) as exc:
            print(f"emulator at normal priority ({exc})")
    vision = None if args.no_vision or not ur_modes else Vision.standalone()
    try:
        if vision is not None:
            vision.start()
        for mode in modes:
            before = 0 if vision is None else vision.inferences
            steal = StealMeter()
            r = run(mode, emulator.host, args.seconds, not args.no_vision)
            stolen = steal.share()
            if mode.startswith("twin"):
                rate = r["inferences"] / args.seconds
            else:
                rate = 0 if vision is None else (vision.inferences - before) / args.seconds
            frames = "" if args.no_vision else f", camera 640x480 @30 fps + inference {rate:.1f} Hz beside"
            loop, parent = r["servo_loop"], r["parent_loop"]
            print(
                f"{mode:14s}{frames}: servo loop p99 period error {loop['p99_error_ms']:.3f} ms, max late "
                f"{loop['max_late_ms']:.2f} ms, {loop['late_over_1ms']} periods > 1 ms late, "
                f"{loop['late_over_5ms']} > 5 ms, of {loop['cycles']}"
                + (
                    f" ({loop['realtime']}; worst call overrun ms {loop['worst']})"
                    if "realtime" in loop
                    else ""
                )
                + f"; parent loop p99 {parent['p99_error_ms']:.2f} ms, max {parent['max_late_ms']:.1f} ms"
                + f"; CPU stolen by the host {stolen:.1%}"
            )
    finally:
        if vision is not None:
            vision.close()
        emulator.close()
    print(machine_line())


if __name__ == "__main__":
    main()
