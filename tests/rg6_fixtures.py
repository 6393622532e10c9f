"""Start the RG6 emulator as its own process on a free loopback port, and make sure it goes away.

The emulator exits by itself when its stdin closes or this process dies; ``stop()`` closes stdin, waits
and kills as a last resort, so no emulator outlives the test run.
"""

from __future__ import annotations

import json
import os
import selectors
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 20.0


class EmulatorProcess:
    def __init__(self, *extra_args: str) -> None:
        command = [sys.executable, "-m", "app.sim.emulators.rg6_main", "--port", "0", *extra_args]
        env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
        self.proc = subprocess.Popen(
            command,
            cwd=REPO_ROOT,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        self._selector = selectors.DefaultSelector()
        self._selector.register(self.proc.stdout, selectors.EVENT_READ)
        try:
            ready = self.read_event(START_TIMEOUT_S)
        except Exception:
            self.stop()
            raise
        self.host = ready["host"]
        self.port = int(ready["port"])

    def read_event(self, timeout_s: float) -> dict:
        if not self._selector.select(timeout_s):
            raise TimeoutError(f"the RG6 emulator printed nothing within {timeout_s} s")
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the RG6 emulator exited (code {self.proc.poll()}) before answering")
        return json.loads(line)

    def command(self, line: str) -> dict:
        """Send a run-time command (``fault silent``, ``object 40``) and wait for its acknowledgement."""
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        event = self.read_event(5.0)
        assert event["event"] == "ack", event
        return event

    def stop(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
                self.proc.wait(timeout=5)
            except (subprocess.TimeoutExpired, BrokenPipeError, OSError):
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._selector.close()
        if self.proc.stdout:
            self.proc.stdout.close()


@pytest.fixture
def rg6_emulator_factory():
    """Call with emulator CLI arguments; every emulator started is stopped after the test."""
    started: list[EmulatorProcess] = []

    def start(*extra_args: str) -> EmulatorProcess:
        emulator = EmulatorProcess(*extra_args)
        started.append(emulator)
        return emulator

    yield start
    for emulator in started:
        emulator.stop()
    for emulator in started:
        assert emulator.proc.poll() is not None, "an RG6 emulator process outlived its test"


@pytest.fixture(scope="module")
def rg6_emulator():
    """One emulator for a test module, 4x faster than real time, no object between the fingers."""
    emulator = EmulatorProcess("--time-scale", "4")
    yield emulator
    emulator.stop()
    assert emulator.proc.poll() is not None
