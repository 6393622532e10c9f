"""What the operator UI costs the machine: the camera renderer, the UI thread, and the jog loop's timing
with the UI running on the real-time twin.

    python bench/bench_tui.py [--jogs 4]

Prints: half-block drawing time per frame (80 x 30 cells), the UI thread's and the process's CPU share on
the Cell pane (live camera) and the Logs pane, and the control-loop period error of 50 mm jogs.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from app.config import load_profile
from app.ui.app import OperatorApp
from app.ui.session import Session
from app.ui.widgets.camera_view import halfblock_lines


def renderer_ms(repeats: int = 20) -> tuple[float, float]:
    """CPU ms per 80 x 30 drawing: fresh random frames (no cached colours), then one flat frame."""
    rng = np.random.default_rng(0)
    noisy = [rng.integers(0, 256, (120, 160, 3), dtype=np.uint8) for _ in range(repeats)]
    flat = np.full((120, 160, 3), (30, 60, 170), dtype=np.uint8)
    halfblock_lines(flat, 80, 30)
    out = []
    for frames in (noisy, [flat] * repeats):
        start = time.thread_time()  # CPU time of this thread: the figure does not depend on the load
        for image in frames:
            halfblock_lines(image, 80, 30)
        out.append((time.thread_time() - start) / repeats * 1e3)
    return out[0], out[1]


async def ui_figures(jogs: int) -> None:
    root = Path(tempfile.mkdtemp(prefix="bench-tui-"))
    session = Session(load_profile("sim"), data_root=root / "data", models_root=root / "models")
    app = OperatorApp(session)
    async with app.run_test(size=(160, 50)) as pilot:
        while not session.connected:
            await asyncio.sleep(0.1)
        await asyncio.sleep(1.0)
        for key, pane in (("1", "Cell (live camera)"), ("6", "Logs")):
            app.action_show({"1": "cell", "6": "logs"}[key])
            await asyncio.sleep(0.5)
            t0, p0, w0 = time.thread_time(), time.process_time(), time.monotonic()
            await asyncio.sleep(4.0)
            wall = time.monotonic() - w0
            print(f"{pane:20s} UI thread CPU {100 * (time.thread_time() - t0) / wall:5.1f} %   "
                  f"process CPU {100 * (time.process_time() - p0) / wall:5.1f} % of one core")  # fmt: skip
        app.action_show("cell")
        session.change_step(3)  # 50 mm
        for k in range(jogs):
            session.release_stop()
            result = await asyncio.to_thread(session.jog, "y", 1 if k % 2 == 0 else -1)
            loop = result.loop
            errors_ms = [f"{v * 1e3:.1f}" for v in (loop.p50_error_s, loop.p99_error_s, loop.max_error_s)]
            print(f"jog 50 mm with the UI: {loop.cycles} cycles, {loop.overruns} overruns, "
                  f"period error p50/p99/max {'/'.join(errors_ms)} ms")  # fmt: skip
        await pilot.press("ctrl+q")
        await asyncio.sleep(1.0)
    session.shutdown()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jogs", type=int, default=4)
    args = parser.parse_args()
    noisy_ms, flat_ms = renderer_ms()
    print(f"half-block frame 80x30 cells: {noisy_ms:.1f} ms CPU (all new colours), {flat_ms:.1f} ms (flat)")
    asyncio.run(ui_figures(args.jogs))
    print(f"(machine: {os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
