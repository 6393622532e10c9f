"""servoL loop timing through the real ur_rtde client against the UR emulator, on this machine.

    python bench/bench_ur_servo.py [--seconds 30] [--backend twin|kinematic] [--faults] [--json]

1. Servo loop: UR5eArm streams a slow +-2 cm sway at the profile period (500 Hz) for --seconds; prints the
   period between cycles (p50/p99/max), overruns (> 1.5 periods), the TCP tracking error, how many
   controller cycles the emulator itself ran late, and every trip of the driver's stale-state rule (the
   emulator stalled; the bench reconnects and goes on).
2. --faults: how long the driver takes to stop and raise after each fault (protective stop, stopped program,
   stalled stream, killed controller), measured from the injection, in ms and in servo cycles.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from app.config.schema import ArmConfig, MotionConfig  # noqa: E402
from app.errors import HardwareError  # noqa: E402
from app.hw.ur5e import UR5eArm  # noqa: E402
from app.sim.emulators.ur_launch import UREmulatorProcess  # noqa: E402


def free_host() -> str:
    for n in range(2, 250):
        host = f"127.0.77.{n}"
        try:
            for port in (30004, 29999, 30003):
                with socket.socket() as sock:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                    sock.bind((host, port))
            return host
        except OSError:
            continue
    raise SystemExit("no free loopback address in 127.0.77.x")


def stats_ms(values_s) -> dict:
    a = np.asarray(values_s) * 1000.0
    return {
        "p50": round(float(np.percentile(a, 50)), 3),
        "p99": round(float(np.percentile(a, 99)), 3),
        "max": round(float(a.max()), 3),
        "n": int(a.size),
    }


def servo_run(arm: UR5eArm, emulator: UREmulatorProcess, seconds: float) -> dict:
    """Stream for ``seconds``; a stale-state trip (a stalled emulator) is counted, reconnected and skipped."""
    cycles, trips = int(seconds / arm.period_s), []
    late_before = emulator.state()["late_cycles"]
    periods, errors = [], []
    done = 0
    while done < cycles:
        start = arm.read_state().tcp_pose_in_base.copy()
        t_prev = time.monotonic()
        try:
            for k in range(cycles - done):
                pose = start.copy()
                pose[0] += 0.02 * np.sin(2 * np.pi * 0.25 * k * arm.period_s)
                arm.servo_tcp(pose)
                arm.wait_period()
                now = time.monotonic()
                periods.append(now - t_prev)
                t_prev = now
                errors.append(float(np.linalg.norm(arm.read_state().tcp_pose_in_base[:3] - pose[:3])))
                done += 1
        except HardwareError as exc:
            trips.append({"after_cycles": done, "reason": str(exc).split(": ", 1)[1].split(";")[0]})
            arm.reconnect()
        finally:
            arm.stop()
    periods_a = np.asarray(periods)
    state = emulator.state()
    return {
        "cycles": cycles,
        "period_ms": stats_ms(periods_a),
        "overruns_over_1.5_periods": int(np.sum(periods_a > 1.5 * arm.period_s)),
        "tracking_error_mm": stats_ms(np.asarray(errors)),  # stats_ms of metres gives mm
        "emulator_late_cycles": state["late_cycles"] - late_before,
        "emulator_max_late_ms": round(state["max_late_ms"], 1),
        "stale_state_trips": trips,
    }


def _until_fault(arm: UR5eArm, inject, max_s: float = 5.0) -> dict:
    pose = arm.read_state().tcp_pose_in_base.copy()
    for _ in range(100):  # the loop runs before the fault
        arm.servo_tcp(pose)
        arm.wait_period()
    t_inject = time.monotonic()
    inject()
    cycles = 0
    try:
        while time.monotonic() - t_inject < max_s:
            arm.servo_tcp(pose)
            arm.wait_period()
            cycles += 1
    except HardwareError as exc:
        return {
            "latency_ms": round((time.monotonic() - t_inject) * 1000, 2),
            "cycles": cycles,
            "reason": str(exc).split(": ", 1)[1].split(";")[0],
        }
    finally:
        arm.stop()
    return {"latency_ms": None, "cycles": cycles, "reason": "no fault detected"}


def unlock_protective_stop(host: str) -> None:
    with socket.create_connection((host, 29999), timeout=2.5) as sock:
        reader = sock.makefile("r")
        reader.readline()
        sock.sendall(b"unlock protective stop\n")
        reader.readline()


def fault_run(arm: UR5eArm, emulator: UREmulatorProcess) -> dict:
    results = {"protective_stop": _until_fault(arm, emulator.protective_stop)}
    unlock_protective_stop(emulator.host)
    arm.reconnect()
    results["program_stopped"] = _until_fault(arm, emulator.stop_program)
    arm.reconnect()
    results["stream_stalled_1500ms"] = _until_fault(arm, lambda: emulator.freeze(1500))
    time.sleep(1.6)
    arm.reconnect()
    results["controller_killed"] = _until_fault(arm, emulator.kill)
    time.sleep(1.0)  # let ur_rtde's own reconnect attempt give up before the controller returns
    emulator.restart()
    arm.reconnect()
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="length of the servo run")
    parser.add_argument("--backend", choices=("twin", "kinematic"), default="twin")
    parser.add_argument("--faults", action="store_true", help="also measure fault detection latency")
    parser.add_argument(
        "--stale-after-cycles",
        type=int,
        default=None,
        help="the driver's stale-state limit (default: the driver's own)",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    emulator = UREmulatorProcess(free_host(), backend=args.backend, unlock_delay_s=0.0).start()
    arm = UR5eArm(ArmConfig(host=emulator.host), MotionConfig())
    if args.stale_after_cycles:
        arm.stale_after_cycles = args.stale_after_cycles
    report: dict = {
        "machine": f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start",
        "backend": args.backend,
        "emulator_scheduling": emulator.ready.get("scheduling"),
    }
    try:
        t0 = time.monotonic()
        arm.connect()
        report["connect_s"] = round(time.monotonic() - t0, 3)
        report["servo"] = servo_run(arm, emulator, args.seconds)
        if args.faults:
            report["faults"] = fault_run(arm, emulator)
    finally:
        arm.close()
        emulator.close()
    report["load_average_end"] = round(os.getloadavg()[0], 2)
    if args.json:
        print(json.dumps(report))
    else:
        print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
