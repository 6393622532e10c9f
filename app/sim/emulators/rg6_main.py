"""Run the RG6 emulator as its own process: ``python -m app.sim.emulators.rg6_main --port 5020``.

Once listening it writes one JSON line to stdout, ``{"event": "listening", "host": ..., "port": ...}``
(``--port 0`` picks a free port, read it there). It exits when stdin closes or its parent process dies,
so a test run can never leave one behind. Lines on stdin switch it at run time, each acknowledged with a
JSON line: ``fault none|silent|safety``, ``object <width_mm>|none``, ``quit``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import os
import sys
import threading
from typing import TYPE_CHECKING

from app.errors import AppError, ConfigError
from app.sim.emulators.entry import run_main
from app.sim.emulators.rg6_model import FAULTS, FingerTiming, RG6FingerModel

if TYPE_CHECKING:
    from app.sim.emulators.rg6_server import RG6Emulator

log = logging.getLogger(__name__)

PARENT_POLL_S = 0.5


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="loopback address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=5020, help="TCP port; 0 picks a free one")
    parser.add_argument("--unit-id", type=int, default=65, help="Modbus unit id of the tool (65)")
    parser.add_argument(
        "--object-width-mm", type=float, default=None, help="object between the fingers (none: no object)"
    )
    parser.add_argument("--time-scale", type=float, default=1.0, help="emulated seconds per wall second")
    parser.add_argument("--stroke-time-s", type=float, default=1.4, help="full 160 mm stroke time")
    parser.add_argument("--start-width-mm", type=float, default=160.0)
    parser.add_argument(
        "--busy-delay-s", type=float, default=0.02, help="busy rises this long after a command (the race)"
    )
    parser.add_argument("--fault", choices=FAULTS, default="none")
    parser.add_argument("--product-code", type=lambda s: int(s, 0), default=0x21, help="0x21 RG6, 0x20 RG2")
    parser.add_argument(
        "--ignore-stdin", action="store_true", help="do not exit when stdin closes (parent watch stays)"
    )


def _emit(event: dict) -> None:
    sys.stdout.write(json.dumps(event) + "\n")
    sys.stdout.flush()


def _build(args: argparse.Namespace) -> RG6Emulator:
    from app.sim.emulators.rg6_server import EmulatorIdentity, RG6Emulator  # pymodbus only when serving

    if args.time_scale <= 0 or not 0.1 <= args.stroke_time_s <= 10.0 or not 0 <= args.busy_delay_s <= 1:
        raise ConfigError(
            f"--time-scale {args.time_scale} must be > 0, --stroke-time-s {args.stroke_time_s} "
            f"within [0.1, 10] and --busy-delay-s {args.busy_delay_s} within [0, 1]"
        )
    model = RG6FingerModel(
        FingerTiming(stroke_time_s=args.stroke_time_s, busy_delay_s=args.busy_delay_s),
        start_width_mm=args.start_width_mm,
        object_width_mm=args.object_width_mm,
        time_scale=args.time_scale,
    )
    identity = EmulatorIdentity(unit_id=args.unit_id, product_code=args.product_code)
    return RG6Emulator(model, identity, fault=args.fault)


def _apply_command(emulator: RG6Emulator, line: str) -> dict:
    words = line.split()
    if not words:
        return {"event": "ignored"}
    try:
        if words[0] == "fault" and len(words) == 2:
            emulator.set_fault(words[1])
        elif words[0] == "object" and len(words) == 2:
            emulator.model.object_width_mm = None if words[1] == "none" else float(words[1])
        else:
            raise ConfigError(f"unknown command {line!r}: use 'fault <name>', 'object <mm>|none' or 'quit'")
    except (AppError, ValueError) as exc:
        return {"event": "error", "command": line, "error": str(exc)}
    return {"event": "ack", "command": line}


def _watch_stdin(loop: asyncio.AbstractEventLoop, emulator: RG6Emulator, done: asyncio.Event) -> None:
    """Reader thread: commands in, EOF (the parent closed the pipe or died) ends the emulator."""
    for raw in sys.stdin:
        line = raw.strip()
        if line == "quit":
            break
        future = asyncio.run_coroutine_threadsafe(_command(emulator, line), loop)
        _emit(future.result())
    log.info("stdin closed (or quit): exiting")
    loop.call_soon_threadsafe(done.set)


async def _command(emulator: RG6Emulator, line: str) -> dict:
    return _apply_command(emulator, line)  # on the loop thread, so the action never sees half a change


async def _watch_parent(done: asyncio.Event) -> None:
    parent = os.getppid()
    while not done.is_set():
        if os.getppid() != parent:
            log.info("parent process %d is gone: exiting", parent)
            done.set()
        await asyncio.sleep(PARENT_POLL_S)


async def serve(args: argparse.Namespace) -> None:
    emulator = _build(args)
    done = asyncio.Event()
    port = await emulator.start(args.host, args.port)
    _emit({"event": "listening", "host": args.host, "port": port, "unit_id": args.unit_id})
    loop = asyncio.get_running_loop()
    if not args.ignore_stdin:
        threading.Thread(target=_watch_stdin, args=(loop, emulator, done), daemon=True).start()
    watcher = asyncio.create_task(_watch_parent(done))
    try:
        await done.wait()
    finally:
        watcher.cancel()
        await emulator.stop()


def run(args: argparse.Namespace) -> int:
    """Entry point for ``python -m app emulate rg6`` (argparse namespace from ``add_arguments``)."""
    asyncio.run(serve(args))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_main("rg6-emulator", __doc__.split("\n\n")[0], add_arguments, run, argv)


if __name__ == "__main__":
    sys.exit(main())
