"""The twin wrist camera behind the ``Camera`` contract, rendered offscreen with MuJoCo.

Frames come at ``camera.fps`` on the cell clock while the camera streams (it starts streaming when
read and stops after ``IDLE_AFTER_S`` of cell time without a read, unless pinned on with
``set_streaming``). The frame of a tick is rendered from the state at that tick:
- fast clock: inside the physics step that crosses the tick, in the stepping thread;
- real-time clock: the physics thread copies the joints at the tick and a camera thread renders
  them, so rendering never stalls the 500 Hz physics.
With ``camera.sim_latency_s`` the frame captured at t shows the state at t - latency; it is stamped
t - ``camera.latency_s``, as the real camera's (so with the two equal the stamps are exact). With
``camera.exposure_time_s`` it is blurred by the camera's motion over the exposure before that: both
come from a short ring of states pushed every control period. The sensor and lens (gains, white
balance, blur, distortion, noise, MJPEG) are ``camera_effects.CameraEffects``.
EGL contexts belong to one thread, so each rendering thread gets its own renderer.
"""

from __future__ import annotations

import logging
import math
import threading

import mujoco
import numpy as np

from app.config.schema import Profile
from app.errors import HardwareError
from app.hw.camera_sources import CONTROL_KEYS, control_value
from app.hw.contracts import Frame
from app.sim.camera_effects import FALLBACK_DEPTH_M, CameraEffects, StateHistory, scene_motion_px

log = logging.getLogger(__name__)

IDLE_AFTER_S = 0.2  # cell time without a read before the camera stops rendering (a collection transit)


class _Offscreen:
    """One EGL/OSMesa context, scene and offscreen buffer: the public-API core of mujoco.Renderer
    without its two extra full-frame copies per render."""

    def __init__(self, model, width: int, height: int) -> None:
        self._gl = mujoco.GLContext(width, height)
        self._gl.make_current()
        self._scene = mujoco.MjvScene(model, maxgeom=500)
        for flag in (mujoco.mjtRndFlag.mjRND_SKYBOX, mujoco.mjtRndFlag.mjRND_REFLECTION):
            self._scene.flags[flag] = 0  # neither is in the scene; each costs a pass on a CPU renderer
        self._option = mujoco.MjvOption()
        self._perturb = mujoco.MjvPerturb()
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._shape = (height, width, 3)
        self._scene_version = 0  # the model's textures as uploaded: FrameRenderer.scene_version

    def render(self, model, data, camera, scene_version: int = 0) -> np.ndarray:
        self._gl.make_current()  # several cells may render in one thread
        if scene_version != self._scene_version:  # a drawn scene rewrote textures: upload them here,
            for tex_id in range(model.ntex):  # in the thread where this context is current
                mujoco.mjr_uploadTexture(model, self._context, tex_id)
            self._scene_version = scene_version
        mujoco.mjv_updateScene(
            model, data, self._option, self._perturb, camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        mujoco.mjr_render(self._rect, self._scene, self._context)
        image = np.empty(self._shape, dtype=np.uint8)
        mujoco.mjr_readPixels(image, None, self._rect, self._context)
        return np.ascontiguousarray(image[::-1])  # OpenGL rows run bottom-up

    def close(self) -> None:
        if self._gl is not None:
            self._gl.make_current()
            self._context.free()
            self._gl.free()
            self._gl = None


class FrameRenderer:
    """Renders the wrist camera for joints ``qpos``: one renderer and scratch MjData per thread."""

    def __init__(
        self,
        model,
        camera_id: int,
        size_px: tuple[int, int],
        noise_std: float,
        seed: int,
        effects: CameraEffects | None = None,
    ):
        """``effects`` is the sensor and lens (default: read noise ``noise_std`` only, seeded)."""
        self._model = model
        self._camera_id = camera_id
        self._width, self._height = size_px
        fovy = float(model.cam_fovy[camera_id])
        self.effects = effects or CameraEffects.read_noise_only(noise_std, fovy, seed)
        table = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table")
        self._table_z_m = float(model.geom_pos[table][2] + model.geom_size[table][2]) if table >= 0 else 0.0
        self._local = threading.local()
        self._owned: list[tuple[int, _Offscreen]] = []
        self.scene_version = 0  # bumped when the model's textures change (TwinCell.show_scene)

    def render(
        self, qpos: np.ndarray, *, stamp_s: float | None = None, blur_from: np.ndarray | None = None
    ) -> np.ndarray:
        """The camera's frame at joints ``qpos``; ``stamp_s`` advances the auto exposure / white
        balance (None: a preview); ``blur_from`` is the state at the start of the exposure."""
        offscreen, data, camera = self._thread_state()
        start = None
        if blur_from is not None:
            data.qpos[:] = blur_from
            mujoco.mj_kinematics(self._model, data)
            mujoco.mj_comPos(self._model, data)
            mujoco.mj_camlight(self._model, data)  # camera frames come from here, not mj_kinematics
            cam = self._camera_id
            start = (data.cam_xpos[cam].copy(), data.cam_xmat[cam].copy())
        data.qpos[:] = qpos
        mujoco.mj_kinematics(self._model, data)
        mujoco.mj_comPos(self._model, data)
        mujoco.mj_camlight(self._model, data)
        image = offscreen.render(self._model, data, camera, self.scene_version)
        motion = None
        if start is not None:
            end = (data.cam_xpos[self._camera_id], data.cam_xmat[self._camera_id])
            size = (self._width, self._height)
            motion = scene_motion_px(start, end, size, self.effects.fovy_deg, self._table_z_m)
        view = self._view(data) if self.effects.needs_view else None
        image = self.effects.process(image, stamp_s, motion, view)
        image.setflags(write=False)
        return image

    def _view(self, data) -> tuple[np.ndarray, float]:
        """The camera's position and how far along its optical axis the table is (the lens blur's
        scene; the object standing on it is nearer by its height, left out)."""
        pos = data.cam_xpos[self._camera_id].copy()
        axis = -data.cam_xmat[self._camera_id].reshape(3, 3)[:, 2]  # MuJoCo cameras look along -z
        if axis[2] > -1e-6:
            return pos, FALLBACK_DEPTH_M
        return pos, float((self._table_z_m - pos[2]) / axis[2])

    def release_thread(self) -> None:
        """Free the calling thread's renderer (EGL contexts must be freed where they are current)."""
        state = getattr(self._local, "state", None)
        if state is not None:
            state[0].close()
            self._local.state = None
            self._owned = [(t, r) for t, r in self._owned if r is not state[0]]

    def close(self) -> None:
        self.release_thread()
        for _, renderer in self._owned:
            try:
                renderer.close()
            except Exception as exc:  # a context made current in another thread may refuse
                log.debug("camera renderer of another thread not freed: %s", exc)
        self._owned = []

    def _thread_state(self):
        state = getattr(self._local, "state", None)
        if state is None:
            renderer = _Offscreen(self._model, self._width, self._height)
            camera = mujoco.MjvCamera()
            camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
            camera.fixedcamid = self._camera_id
            state = (renderer, mujoco.MjData(self._model), camera)
            self._local.state = state
            self._owned.append((threading.get_ident(), renderer))
        return state


class TwinCamera:
    """Implements ``app.hw.contracts.Camera`` on the twin."""

    def __init__(self, physics, clock, profile: Profile, size_px: tuple[int, int], seed: int) -> None:
        self.width_px, self.height_px = int(size_px[0]), int(size_px[1])
        self._physics = physics
        self._clock = clock
        self._interval_s = 1.0 / float(profile.camera.fps)
        # Older than this, the latest frame is from before an idle stretch: render a fresh one. The
        # real-time camera thread publishes a frame a render time after its tick, hence more slack.
        slack_s = self._interval_s if clock.realtime else physics.period_s
        self._stale_after_s = self._interval_s + slack_s
        self._stamp_offset_s = float(profile.camera.latency_s)  # taken off every stamp, as on the cell
        self._camera_cfg = profile.camera  # the controls it honours, for the doctor
        fovy = float(physics.model.cam_fovy[physics.idx.camera])
        self._effects = CameraEffects(profile.camera, fovy, profile.scene.light_temperature_k, seed)
        self._renderer = FrameRenderer(
            physics.model, physics.idx.camera, size_px, profile.camera.noise_std, seed, self._effects
        )
        # Latency and exposure: the frame of tick t shows the state at t - latency, blurred by the
        # camera's motion over the exposure before that; a ring of recent states serves both.
        self._history: StateHistory | None = None
        if self._effects.timed:
            span_s = self._effects.latency_s + self._effects.exposure_time_s + 2 * self._interval_s
            self._history = StateHistory(physics.model.nq, span_s, physics.period_s)
        self._cond = threading.Condition()
        self._latest: Frame | None = None
        self._seq = 0
        self._next_tick_s = self._tick_after(physics.time_s)
        self._active_until_s = -math.inf
        self._pinned = False
        self._closed = False
        # real-time: the next job for the camera thread, (qpos, qpos at the exposure start, stamp)
        self._pending: tuple[np.ndarray, np.ndarray | None, float] | None = None
        self._thread: threading.Thread | None = None
        if clock.realtime:
            self._thread = threading.Thread(target=self._render_loop, name="twin-camera", daemon=True)
            self._thread.start()
        physics.add_hooks(after=self._after_period)

    # --- contract -------------------------------------------------------------------------------

    def latest(self) -> Frame | None:
        """The newest frame; after an idle stretch one is rendered now so it is never stale."""
        self._check_open()
        now = self._clock.now()
        self._mark_read(now)
        frame = self._latest
        if frame is None or now - (frame.timestamp_s + self._stamp_offset_s) > self._stale_after_s:
            with self._physics.lock:
                stamp = self._physics.time_s
                qpos, start = self._capture_state(stamp)
            self._publish(self._renderer.render(qpos, stamp_s=stamp, blur_from=start), stamp)
        return self._latest

    def wait_newer(self, seq: int, timeout_s: float) -> Frame:
        self._check_open()
        self._mark_read(self._clock.now())
        newer = lambda: self._latest is not None and self._seq > seq  # noqa: E731
        if self._clock.realtime:
            with self._cond:
                ok = self._cond.wait_for(lambda: newer() or self._closed, timeout_s) and not self._closed
        else:
            ok = self._clock.wait_until(newer, timeout_s)
        if not ok:
            raise HardwareError(
                f"no camera frame newer than #{seq} within {timeout_s:.2f} s: the twin camera is "
                "closed or the CPU cannot keep up; check camera.fps and the machine load"
            )
        frame = self._latest
        assert frame is not None  # newer() held, and a published frame is never withdrawn
        return frame

    def close(self) -> None:
        self._closed = True
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._renderer.close()

    # --- twin helpers ---------------------------------------------------------------------------

    def set_streaming(self, enabled: bool) -> None:
        """Pin streaming on (frames at every tick even without reads) or back to read-driven."""
        self._pinned = bool(enabled)

    def apply_sensor(self, *, exposure_gain: float, white_balance_k: float, noise_std: float) -> None:
        """Set the locked exposure gain, white balance (K) and read noise (scene randomisation); with
        auto exposure / white balance on, the first two are where the loops start from."""
        self._effects.set_sensor(
            exposure_gain=exposure_gain, white_balance_k=white_balance_k, noise_std=noise_std
        )

    def set_light_temperature(self, kelvin: float) -> None:
        """The scene lights' colour temperature (K), seen through the camera's white balance."""
        self._effects.set_light_temperature(kelvin)

    @property
    def effects(self) -> CameraEffects:
        """The sensor and lens pipeline (its gains show what auto exposure / white balance chose)."""
        return self._effects

    @property
    def controls(self) -> dict[str, dict[str, object]]:
        """The camera controls as the doctor shows a real camera's, in its V4L2 units: the twin honours
        every key, so what it reads back is what was asked for."""
        values = {key: control_value(self._camera_cfg, key) for key in CONTROL_KEYS}
        return {key: {"requested": v, "read_back": v, "took": True} for key, v in values.items()}

    @property
    def streaming(self) -> bool:
        return self._pinned or self._physics.time_s < self._active_until_s

    def render_now(self) -> np.ndarray:
        """An image of the current state, outside the frame sequence (for previews and tests): the
        sensor's gains, lens, noise and compression, but no latency, no blur, and the auto loops hold."""
        with self._physics.lock:
            qpos = self._physics.data.qpos.copy()
        return self._renderer.render(qpos)

    # --- internals ------------------------------------------------------------------------------

    def _tick_after(self, t: float) -> float:
        return (math.floor(t / self._interval_s + 1e-9) + 1) * self._interval_s

    def _mark_read(self, now: float) -> None:
        self._active_until_s = max(self._active_until_s, now + IDLE_AFTER_S)

    def _after_period(self) -> None:
        """Physics hook (lock held): at a crossed frame tick, render or hand the state over."""
        now = self._physics.time_s
        if self._history is not None:
            self._history.push(now, self._physics.data.qpos)
        if now < self._next_tick_s - 1e-9:
            return
        self._next_tick_s = self._tick_after(now)
        if self._closed or not self.streaming:
            return
        qpos, start = self._capture_state(now)
        if self._thread is None:
            self._publish(self._renderer.render(qpos, stamp_s=now, blur_from=start), now)
        else:
            with self._cond:
                self._pending = (qpos, start, now)
                self._cond.notify_all()

    def _capture_state(self, stamp_s: float) -> tuple[np.ndarray, np.ndarray | None]:
        """(lock held) The state the frame stamped ``stamp_s`` shows, and the state at the start of
        its exposure (None without an exposure time)."""
        qpos = self._physics.data.qpos.copy()
        history = self._history
        if history is None:
            return qpos, None
        latency, exposure = self._effects.latency_s, self._effects.exposure_time_s
        if latency > 0:
            shown = history.at(stamp_s - latency)
            qpos = qpos if shown is None else shown
        start = history.at(stamp_s - latency - exposure) if exposure > 0 else None
        return qpos, start

    def _render_loop(self) -> None:
        while not self._closed:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._closed, 0.5)
                job, self._pending = self._pending, None
            if job is not None and not self._closed:
                qpos, start, stamp = job
                self._publish(self._renderer.render(qpos, stamp_s=stamp, blur_from=start), stamp)
        self._renderer.release_thread()

    def _publish(self, image: np.ndarray, captured_s: float) -> None:
        stamp_s = captured_s - self._stamp_offset_s
        with self._cond:
            if self._latest is not None and stamp_s < self._latest.timestamp_s:
                return  # a render that lost the race to a newer frame: keep time order
            self._seq += 1
            self._latest = Frame(image=image, timestamp_s=stamp_s, seq=self._seq)
            self._cond.notify_all()

    def _check_open(self) -> None:
        if self._closed:
            raise HardwareError("the twin camera is closed: build the cell again to read it")
