"""A stand-in for the vision side (run as a script by tests/test_servo_process.py): opens the servo
process on the UR emulator at argv[1], streams a slow circle through the guarded arm and prints
``servo_pid <pid>`` once moving, then keeps streaming until it is killed."""

from __future__ import annotations

import sys

import numpy as np

from app.cell_factory import guard_arm
from app.config import load_profile
from app.control.rt import ServoLink


def main(host: str) -> None:
    profile = load_profile("emulated").with_overrides(
        {"arm": {"host": host, "servo_process": True}}, reason="test: the vision side"
    )
    link = ServoLink(profile).start()
    guard = guard_arm(link, profile)
    centre = guard.read_state().tcp_pose_in_base.copy()
    announced, k = False, 0
    while True:
        k += 1
        t = k * link.period_s  # by cycles: a slow first cycle must not jump the target
        ramp = min(1.0, t / 0.5)  # ease in: the first setpoint is where the arm stands
        target = centre.copy()
        target[:2] += 0.02 * ramp * np.array([np.sin(2 * t), 1.0 - np.cos(2 * t)])
        guard.cycle_state()
        guard.servo(target)
        guard.wait_period()
        if not announced and t > 0.6:
            print(f"servo_pid {link.pid}", flush=True)
            announced = True


if __name__ == "__main__":
    main(sys.argv[1])
