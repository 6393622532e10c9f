"""The stop key (space, a priority binding) halts a running job and the arm on the twin.

From the key press on, no setpoint reaches the arm (the stop latch drops them) and the twin's servo
target stays where the stop put it, so the commanded TCP velocity is zero from the next control cycle.
The measured TCP, a mass on stiff joint servos, then comes to rest within a few cycles. Every physics
cycle is recorded by a hook in the twin's stepping thread, so nothing is missed while the UI runs.
"""

from __future__ import annotations

import asyncio
import dataclasses
import threading

import numpy as np
import pytest
from helpers_tui import make_session, motion_job, running_app, wait_for, wait_job

pytestmark = pytest.mark.timeout(180)

SETTLED_MPS = 0.005


class CycleRecorder:
    """(cell time, joint goal, TCP speed, TCP position) at the end of every physics period."""

    def __init__(self, twin) -> None:
        self.twin = twin
        self.rows: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        self.on = threading.Event()
        twin.physics.add_hooks(after=self._after)

    def _after(self) -> None:
        if self.on.is_set():
            p, arm = self.twin.physics, self.twin.arm
            tcp = arm.tcp_pose_from_joints(p.arm_joints())[:3]
            self.rows.append((p.time_s, arm.joint_goal_rad, p.tcp_speed_in_base()[:3], tcp))

    def after(self, t_s: float) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
        return [r for r in self.rows if r[0] > t_s]


def test_stop_key_halts_a_jog_and_the_arm(sim_profile, tmp_path):
    asyncio.run(_stop_key_halts(sim_profile, tmp_path))


async def _stop_key_halts(sim_profile, tmp_path):
    session = make_session(sim_profile, tmp_path)
    async with running_app(session) as (app, pilot):
        twin, gate = session.twin, session.gate
        recorder = CycleRecorder(twin)
        await pilot.press("right_square_bracket", "right_square_bracket")  # the largest jog step
        assert session.jog_step[0] == pytest.approx(0.05)
        # a slower jog (2 s for the 50 mm) leaves the test time to press the key mid-motion
        session.jog_motion_cfg = dataclasses.replace(session.jog_motion_cfg, max_speed_mps=0.025)
        sent_before = gate.commands_sent
        recorder.on.set()
        await pilot.press("y")
        # 0.4 s of streaming: the jog is at its cruise speed, with more than a second still to go
        await wait_for(pilot, lambda: gate.commands_sent > sent_before + 200, 10, "the jog to stream")
        assert session.jobs.current() is not None, session.jobs.last()
        await pilot.press("space")
        sent_at_stop = gate.commands_sent
        halt = gate.last_halt_state
        await pilot.pause(0.3)
        recorder.on.clear()
        assert gate.halts == 1 and session.stop_event.is_set() and halt is not None
        just_before = [
            np.linalg.norm(v)
            for t, _, v, _ in recorder.rows
            if halt.timestamp_s - 0.1 <= t <= halt.timestamp_s
        ]
        assert max(just_before) > 0.01  # the arm was moving in the 100 ms before the stop
        assert gate.commands_sent == sent_at_stop, "a setpoint reached the arm after the stop key"

        after = recorder.after(halt.timestamp_s)
        assert len(after) > 50
        # commanded motion: the servo target never moves again after the stop (zero commanded velocity
        # from the first control cycle on)
        goals = np.array([g for _, g, _, _ in after])
        assert np.abs(goals - goals[0]).max() < 1e-12
        # measured motion: the TCP is at rest within a few cycles and stays there, barely coasting
        t_ms = np.array([t - halt.timestamp_s for t, _, _, _ in after]) * 1e3
        speeds = np.array([np.linalg.norm(v) for _, _, v, _ in after])
        moving = np.flatnonzero(speeds >= SETTLED_MPS)
        settle_ms = t_ms[moving[-1]] if moving.size else 0.0
        assert settle_ms <= 40.0, list(zip(t_ms, speeds, strict=True))[:40]
        coast_m = np.linalg.norm(after[-1][3] - halt.tcp_pose_in_base[:3])
        assert coast_m < 0.002

        job = await wait_job(pilot, session, "jog", 20)
        assert job.status == "stopped" and job.result.cancelled
        assert "stopped" in str(app.query_one("#status").render())
        # the next operator action releases the latch: a jog works again
        await pilot.press("left_square_bracket", "left_square_bracket")
        job, _ = await motion_job(pilot, session, ("Y",), "jog y-", 20)
        assert job.status == "done" and job.result.arrived, job.error


def test_quit_stops_the_job_then_closes_camera_gripper_arm(sim_profile, tmp_path):
    asyncio.run(_quit_in_order(sim_profile, tmp_path))


async def _quit_in_order(sim_profile, tmp_path):
    session = make_session(sim_profile, tmp_path)
    closed: list[str] = []
    async with running_app(session) as (app, pilot):
        cell = session.cell
        for name in ("camera", "gripper", "arm"):  # spy on the real devices' close, keep its effect
            device = getattr(cell, name)
            device.close = lambda d=device, n=name, f=device.close: (closed.append(n), f())[1]
        await pilot.press("right_square_bracket", "right_square_bracket")  # 50 mm at 20 mm/s: 2.5 s
        session.jog_motion_cfg = dataclasses.replace(session.jog_motion_cfg, max_speed_mps=0.02)
        sent = session.gate.commands_sent
        await pilot.press("y")
        await wait_for(pilot, lambda: session.gate.commands_sent > sent + 100, 10, "the jog to stream")
        await pilot.press("ctrl+q")
        await wait_for(pilot, lambda: app.return_code is not None, 20, "the app to exit")
    job = session.jobs.last()
    assert job.name == "jog y+" and job.status == "stopped"
    assert session.gate.halts >= 1
    assert closed == ["camera", "gripper", "arm"]
    assert not session.twin.arm.read_state().connected  # the twin arm is closed
    assert all(link.state == "closed" for link in session.links().values())
