"""``python -m app emulate ur|rg6``: run a device emulator in the foreground, for the real drivers to talk to.

``emulate ur --host 127.0.0.2`` serves the UR controller's RTDE (30004), dashboard (29999) and script
(30003) ports on that loopback address, and with the twin backend the wrist camera as MJPEG over HTTP on
8081; point a profile's ``[arm] host`` and ``camera.device`` at them (``profiles/emulated.toml`` does). Fault
switches are typed on stdin (``protective_stop``, ``stop_program``, ``freeze 500``, ``camera off``,
``state`` ...); Ctrl-D or Ctrl-C ends it. ``emulate rg6 --object-from-profile emulated`` puts the profile's
twin object between the emulated fingers.
"""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    emulate = sub.add_parser("emulate", help="run the UR controller or RG6 emulator on a loopback address")
    devices = emulate.add_subparsers(dest="device", metavar="DEVICE", required=True)
    _register_ur(devices)
    _register_rg6(devices)


def _register_ur(devices: argparse._SubParsersAction) -> None:
    from app.sim.emulators import ur_main

    ur = devices.add_parser(
        "ur", help="UR e-Series controller: RTDE, dashboard and script port (ur_rtde 1.6.5)"
    )
    ur_main.add_arguments(ur)
    ur.set_defaults(func=run_ur)


def run_ur(args: argparse.Namespace) -> int:
    from app.sim.emulators import ur_main

    return ur_main.run(args)


def _register_rg6(devices: argparse._SubParsersAction) -> None:
    from app.sim.emulators import rg6_main  # imports pymodbus only when it serves

    rg6 = devices.add_parser("rg6", help="OnRobot RG6 behind a Compute Box: Modbus TCP, unit 65")
    rg6_main.add_arguments(rg6)
    rg6.add_argument(
        "--object-from-profile",
        default=None,
        metavar="PROFILE",
        help="object between the fingers: the twin object of this profile's [scene] (its narrower side)",
    )
    rg6.set_defaults(func=run_rg6)


def run_rg6(args: argparse.Namespace) -> int:
    from app.sim.emulators import rg6_main

    if args.object_from_profile and args.object_width_mm is None:
        args.object_width_mm = profile_object_width_mm(args.object_from_profile)
    return rg6_main.run(args)


def profile_object_width_mm(profile_name: str) -> float:
    """The twin object's width across the fingers (its narrower horizontal side), mm."""
    from app.config import load_profile
    from app.sim.scene_objects import object_spec

    size_m = object_spec(load_profile(profile_name).scene.object).size_m
    return round(1000.0 * min(size_m[0], size_m[1]), 1)
