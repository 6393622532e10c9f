"""The script port (30003): URScript programs arrive as text and are started on the controller.

A complete top-level ``def|sec name():`` ... unindented ``end`` block is one program; a single top-level
line is a one-line program. ``def rtde_control():`` becomes the emulated register loop
(:class:`ControlScript`), with the register offsets ur_rtde injected into the text. Any other program
only has its literal ``write_output_integer_register(n, v)`` calls replayed, one per cycle, which is
what ur_rtde's custom-script handshake waits for. ``sec`` programs are logged and ignored.
"""

from __future__ import annotations

import logging
import re
import socket
import threading
from dataclasses import dataclass

from app.sim.emulators.ur_control_script import ControlScript

log = logging.getLogger(__name__)

_BLOCK_START = re.compile(r"^(def|sec)\s+([A-Za-z_]\w*)\s*\(\s*\)\s*:")
# ur_rtde puts the offset digits right after the marker comment, i.e. at the start of the next line.
_OFFSET = re.compile(r"#\s*(int|float) register offset\s*\n\s*(\d+)")
# ur_rtde writes the register as "offset +n": accept a sum of literals
_WRITE_INT = re.compile(r"write_output_integer_register\(\s*([\d\s+]+?)\s*,\s*(-?\d+)\s*\)")


@dataclass
class ScriptText:
    kind: str  # "def", "sec" or "line"
    name: str
    text: str


class ProgramAssembler:
    """Splits the byte stream of one script-port connection into complete programs."""

    def __init__(self) -> None:
        self._pending = ""
        self._block: list[str] | None = None
        self._head: tuple[str, str] | None = None

    def feed(self, data: bytes) -> list[ScriptText]:
        self._pending += data.decode("utf-8", errors="replace")
        *lines, self._pending = self._pending.split("\n")
        done: list[ScriptText] = []
        for line in lines:
            done.extend(self._line(line))
        return done

    def _line(self, line: str) -> list[ScriptText]:
        if self._block is not None:
            self._block.append(line)
            if line.rstrip() == "end":  # unindented: the end of the top-level block
                kind, name = self._head or ("def", "?")
                text = "\n".join(self._block) + "\n"
                self._block, self._head = None, None
                return [ScriptText(kind, name, text)]
            return []
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            return []
        match = _BLOCK_START.match(line)
        if match:
            self._block, self._head = [line], (match.group(1), match.group(2))
            return []
        return [ScriptText("line", stripped.split("(")[0], stripped + "\n")]


class RegisterWriterProgram:
    """A program we cannot interpret: replay its literal integer-register writes, then end."""

    def __init__(self, name: str, writes: list[tuple[int, int]]):
        self.name = name
        self.all_writes = list(writes)
        self.writes = list(writes)

    def fresh(self) -> RegisterWriterProgram:
        return RegisterWriterProgram(self.name, self.all_writes)

    def begin(self, ctrl) -> None:
        pass

    def end(self, ctrl) -> None:
        pass

    def step(self, ctrl) -> None:
        if self.writes:
            register, value = self.writes.pop(0)
            ctrl.regs.out_int[register] = value
        else:
            ctrl.stop_program("end of program")


def build_program(script: ScriptText):
    """The program object for one uploaded script, or None for ``sec`` programs (ignored)."""
    if script.kind == "sec":
        log.info("secondary program %s ignored", script.name)
        return None
    if script.kind == "def" and script.name == "rtde_control":
        offsets = {kind: int(value) for kind, value in _OFFSET.findall(script.text)}
        return ControlScript(int_offset=offsets.get("int", 0), double_offset=offsets.get("float", 0))
    writes = [(sum(int(t) for t in r.split("+")), int(v)) for r, v in _WRITE_INT.findall(script.text)]
    return RegisterWriterProgram(script.name, writes)


def serve_script_port(listener: socket.socket, controller, stop: threading.Event) -> None:
    """Accept loop: each connection stays open (ur_rtde keeps it for the whole session)."""
    while not stop.is_set():
        try:
            conn, _ = listener.accept()
        except OSError:
            return
        threading.Thread(target=_read_scripts, args=(conn, controller), daemon=True, name="ur-script").start()


def _read_scripts(conn: socket.socket, controller) -> None:
    assembler = ProgramAssembler()
    with conn:
        while True:
            try:
                data = conn.recv(65536)
            except OSError:
                return
            if not data:
                return
            for script in assembler.feed(data):
                program = build_program(script)
                if program is not None:
                    log.debug(
                        "script port: %s program %s (%d bytes)", script.kind, script.name, len(script.text)
                    )
                    controller.load_program(program)
