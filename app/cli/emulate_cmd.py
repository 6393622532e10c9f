"""``python -m app emulate ur|rg6``: run a device emulator in the foreground, for the real drivers to talk to.

``emulate ur --host 127.0.0.2`` serves the UR controller's RTDE (30004), dashboard (29999) and script
(30003) ports on that loopback address; point a profile's ``[arm] host`` at it. Fault switches are typed
on stdin (``protective_stop``, ``stop_program``, ``freeze 500``, ``state`` ...); Ctrl-D or Ctrl-C ends it.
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
    rg6.set_defaults(func=run_rg6)


def run_rg6(args: argparse.Namespace) -> int:
    from app.sim.emulators import rg6_main

    return rg6_main.run(args)
