"""The RTDE server (port 30004): per-connection handshake and recipes, and the data stream.

Each connection gets its own recipe ids (inputs numbered 1, 2, ... in setup order), and every input package
is decoded with the recipe that connection defined. An input field owned by another live connection is
answered ``IN_USE``, as a real controller does. After ``S`` the connection receives one data package per
controller cycle at the requested rate (at most 500 Hz).
"""

from __future__ import annotations

import contextlib
import logging
import socket
import struct
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from app.sim.emulators import ur_rtde_wire as wire
from app.sim.emulators.ur_controller import CONTROLLER_VERSION
from app.sim.emulators.ur_snapshot import field_reader

if TYPE_CHECKING:
    from app.sim.emulators.ur_controller import URController

log = logging.getLogger(__name__)

SEND_TIMEOUT_S = 1.0  # a client that stops reading for this long is dropped rather than stalling the cycle


class RTDEConnection:
    def __init__(self, sock: _BlockingReads, hub: RTDEHub):
        self.sock, self.hub = sock, hub
        self.send_lock = threading.Lock()
        self.output: wire.Recipe | None = None
        self.readers: list[Callable[[URController, dict[str, object]], object]] = []
        self.inputs: dict[int, wire.Recipe] = {}
        self.next_input_id = 1
        self.next_output_id = 1
        self.decimation = 1
        self.started = False
        self.alive = True

    def serve(self) -> None:
        try:
            while self.alive:
                msg_type, payload = wire.read_message(self.sock)
                self._handle(msg_type, payload)
        except (ConnectionError, OSError) as exc:
            log.debug("RTDE connection closed: %s", exc)
        finally:
            self.close()

    def close(self) -> None:
        self.alive = False
        self.hub.release(self)
        with contextlib.suppress(OSError):
            self.sock.close()

    def send(self, data: bytes) -> None:
        with self.send_lock:
            try:
                self.sock.sendall(data)
            except OSError as exc:
                log.info("RTDE client stopped reading (%s): dropping the connection", exc)
                self.alive = False
                with contextlib.suppress(OSError):
                    self.sock.shutdown(socket.SHUT_RDWR)

    def _handle(self, msg_type: int, payload: bytes) -> None:
        if msg_type == wire.MSG_DATA:
            self._input_package(payload)
        elif msg_type == wire.MSG_PROTOCOL_VERSION:
            version = struct.unpack(">H", payload[:2])[0] if len(payload) >= 2 else 0
            self.send(wire.pack_message(msg_type, bytes([1 if version == 2 else 0])))
        elif msg_type == wire.MSG_CONTROLLER_VERSION:
            self.send(wire.pack_message(msg_type, struct.pack(">IIII", *CONTROLLER_VERSION)))
        elif msg_type == wire.MSG_SETUP_OUTPUTS:
            self._setup_outputs(payload)
        elif msg_type == wire.MSG_SETUP_INPUTS:
            self._setup_inputs(payload)
        elif msg_type == wire.MSG_START:
            self.started = self.output is not None and self.output.valid
            self.send(wire.pack_message(msg_type, bytes([1 if self.started else 0])))
        elif msg_type == wire.MSG_PAUSE:
            self.started = False
            self.send(wire.pack_message(msg_type, bytes([1])))
        else:
            log.debug("ignoring RTDE message type %r", chr(msg_type))

    def _setup_outputs(self, payload: bytes) -> None:
        frequency = struct.unpack(">d", payload[:8])[0] if len(payload) >= 8 else 500.0
        names = wire.parse_names(payload[8:])
        types = tuple(wire.field_type(n, "output") or "NOT_FOUND" for n in names)
        recipe = wire.Recipe(self.next_output_id, tuple(names), types)
        self.next_output_id += 1
        if recipe.valid:
            self.output = recipe
            self.readers = [field_reader(n) for n in names]
            self.decimation = max(1, round(500.0 / max(1.0, min(frequency, 500.0))))
        else:
            log.warning(
                "output recipe has unknown fields: %s",
                [n for n, t in zip(names, types, strict=True) if t == "NOT_FOUND"],
            )
        self.send(wire.pack_message(wire.MSG_SETUP_OUTPUTS, bytes([recipe.recipe_id]) + recipe.type_list()))

    def _setup_inputs(self, payload: bytes) -> None:
        names = wire.parse_names(payload)
        taken = self.hub.claimed_by_others(self, names)
        types = tuple("IN_USE" if n in taken else (wire.field_type(n, "input") or "NOT_FOUND") for n in names)
        recipe = wire.Recipe(self.next_input_id, tuple(names), types)
        if recipe.valid:
            self.inputs[recipe.recipe_id] = recipe
            self.next_input_id += 1
            self.hub.claim(self, names)
            reply_id = recipe.recipe_id
        else:
            reply_id = 0
            log.warning("input recipe refused: %s", dict(zip(names, types, strict=True)))
        self.send(wire.pack_message(wire.MSG_SETUP_INPUTS, bytes([reply_id]) + recipe.type_list()))

    def _input_package(self, payload: bytes) -> None:
        if not payload:
            return
        recipe = self.inputs.get(payload[0])
        if recipe is None:
            log.warning("input package for unknown recipe id %d ignored", payload[0])
            return
        self.hub.controller.write_inputs(wire.decode_inputs(recipe, payload[1:]))


class RTDEHub:
    """All RTDE connections of one emulator: input ownership and the per-cycle stream."""

    def __init__(self, controller: URController):
        self.controller = controller
        self._lock = threading.Lock()
        self._connections: list[RTDEConnection] = []
        self._owners: dict[str, RTDEConnection] = {}

    def serve(self, listener: socket.socket, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                sock, _ = listener.accept()
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(SEND_TIMEOUT_S)
            conn = RTDEConnection(_BlockingReads(sock), self)
            with self._lock:
                self._connections.append(conn)
            threading.Thread(target=conn.serve, daemon=True, name="ur-rtde").start()

    def claimed_by_others(self, conn: RTDEConnection, names: list[str]) -> set[str]:
        with self._lock:
            return {n for n in names if self._owners.get(n, conn) is not conn}

    def claim(self, conn: RTDEConnection, names: list[str]) -> None:
        with self._lock:
            for n in names:
                self._owners[n] = conn

    def release(self, conn: RTDEConnection) -> None:
        with self._lock:
            self._owners = {n: c for n, c in self._owners.items() if c is not conn}
            if conn in self._connections:
                self._connections.remove(conn)

    def stream(self, tick: int) -> None:
        """Called by the cycle after each controller tick: pack under the controller lock, send outside."""
        ctrl = self.controller
        if ctrl.stream_frozen_until > time.monotonic():
            return
        with self._lock:
            due = [c for c in self._connections if c.started and c.alive and tick % c.decimation == 0]
        if not due:
            return
        packets = []
        with ctrl.lock:
            snapshot = ctrl.snapshot
            for conn in due:
                recipe = conn.output
                assert recipe is not None  # started: it has a valid output recipe
                values = wire.flatten([read(ctrl, snapshot) for read in conn.readers])
                body = bytes([recipe.recipe_id]) + recipe.layout.pack(*values)
                packets.append((conn, wire.pack_message(wire.MSG_DATA, body)))
        for conn, packet in packets:
            conn.send(packet)


class _BlockingReads:
    """A socket whose reads wait forever while writes keep their timeout (one timeout serves both)."""

    def __init__(self, sock: socket.socket):
        self._sock = sock

    def recv(self, count: int) -> bytes:
        while True:
            try:
                return self._sock.recv(count)
            except TimeoutError:
                continue

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sock, name)
