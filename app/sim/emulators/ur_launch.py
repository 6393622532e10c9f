"""Start a UR emulator process and drive its fault switches (for tests, benchmarks and demos).

The emulator must be its own process: ur_rtde's constructors hold the GIL, so an emulator thread in the
client's interpreter would freeze while the client connects. It exits by itself when its stdin closes or
this process dies; ``close()`` closes stdin, waits, and kills as a last resort.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from app.errors import HardwareError

log = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parents[3]
START_TIMEOUT_S = 30.0
COMMAND_TIMEOUT_S = 5.0


class UREmulatorProcess:
    """One emulator on one loopback address. ``start()`` returns once all three ports listen."""

    def __init__(
        self,
        host: str = "127.0.0.2",
        backend: str = "twin",
        profile: str = "sim",
        unlock_delay_s: float = 5.0,
        extra_args: tuple[str, ...] = (),
    ):
        self.host = host
        self.args = [
            "--host",
            host,
            "--backend",
            backend,
            "--profile",
            profile,
            "--unlock-delay-s",
            str(unlock_delay_s),
            *extra_args,
        ]
        self.proc: subprocess.Popen[str] | None = None
        self.ready: dict = {}
        self._events: queue.Queue = queue.Queue()
        self._log = tempfile.NamedTemporaryFile(prefix="ur-emulator-", suffix=".log", delete=False)  # noqa: SIM115
        self.log_path = Path(self._log.name)

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc else None

    @property
    def camera_url(self) -> str | None:
        """The wrist camera stream (twin backend), or None."""
        return self.ready.get("camera")

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def start(self, timeout_s: float = START_TIMEOUT_S) -> UREmulatorProcess:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO_ROOT), os.environ.get("PYTHONPATH", "")]))
        self._events = queue.Queue()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.sim.emulators.ur_main", *self.args],
            cwd=REPO_ROOT,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            text=True,
        )
        threading.Thread(target=self._read_events, args=(self.proc,), daemon=True, name="ur-emu-out").start()
        try:
            self.ready = self._next_event(timeout_s)
        except HardwareError:
            self.close()
            raise
        if self.ready.get("event") != "listening":
            self.close()
            raise HardwareError(
                f"the UR emulator answered {self.ready} instead of listening; see {self.log_path}"
            )
        return self

    def _read_events(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None  # started with stdout=PIPE
        for line in proc.stdout:
            try:
                self._events.put(json.loads(line))
            except json.JSONDecodeError:
                log.debug("UR emulator said %r", line)
        self._events.put(None)  # end of output: the process exited

    def _next_event(self, timeout_s: float) -> dict:
        try:
            event = self._events.get(timeout=timeout_s)
        except queue.Empty:
            raise HardwareError(
                f"the UR emulator on {self.host} said nothing within {timeout_s:.0f} s; see {self.log_path}"
            ) from None
        if event is None:
            code = self.proc.wait(timeout=5) if self.proc else None
            raise HardwareError(f"the UR emulator on {self.host} exited (code {code}): {self.log_tail()}")
        return event

    def log_tail(self, lines: int = 5) -> str:
        try:
            return " | ".join(self.log_path.read_text(errors="replace").strip().splitlines()[-lines:])
        except OSError:
            return "(no log)"

    # ----- fault switches ------------------------------------------------------------------------------
    def command(self, line: str, timeout_s: float = COMMAND_TIMEOUT_S) -> dict:
        proc = self.proc
        if proc is None or not self.alive:
            raise HardwareError(f"the UR emulator on {self.host} is not running")
        assert proc.stdin is not None  # started with stdin=PIPE
        proc.stdin.write(line + "\n")
        proc.stdin.flush()
        event = self._next_event(timeout_s)
        if event.get("event") == "error":
            raise HardwareError(f"UR emulator refused {line!r}: {event.get('error')}")
        return event

    def protective_stop(self) -> None:
        self.command("protective_stop")

    def emergency_stop(self, pressed: bool = True) -> None:
        self.command(f"emergency_stop {'on' if pressed else 'off'}")

    def stop_program(self) -> None:
        self.command("stop_program")

    def freeze(self, duration_ms: float) -> None:
        """No data packages for this long (the controller keeps running): a stalled link."""
        self.command(f"freeze {duration_ms:g}")

    def set_remote_control(self, enabled: bool) -> None:
        self.command(f"remote_control {'on' if enabled else 'off'}")

    def place(self, joints_rad) -> None:
        self.command("place " + " ".join(f"{float(q):.9f}" for q in joints_rad))

    def state(self) -> dict:
        return self.command("state")

    def set_camera(self, streaming: bool) -> None:
        """Pause (False) or resume the wrist camera stream: a camera that stalls."""
        self.command(f"camera {'on' if streaming else 'off'}")

    # ----- lifetime ------------------------------------------------------------------------------------
    def kill(self) -> None:
        """SIGKILL: the controller vanishes, as a pulled plug or a crashed controller does."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)

    def restart(self, timeout_s: float = START_TIMEOUT_S) -> UREmulatorProcess:
        self.close(remove_log=False)
        return self.start(timeout_s)

    def close(self, remove_log: bool = True) -> None:
        proc = self.proc
        if proc is not None:
            try:
                assert proc.stdin is not None  # started with stdin=PIPE
                proc.stdin.close()  # the emulator exits on end of input
                proc.wait(timeout=5)
            except (subprocess.TimeoutExpired, OSError):
                proc.kill()
                proc.wait(timeout=5)
        if remove_log:
            self._log.close()
            self.log_path.unlink(missing_ok=True)

    def __enter__(self) -> UREmulatorProcess:
        return self.start() if self.proc is None else self

    def __exit__(self, *exc) -> None:
        self.close()
