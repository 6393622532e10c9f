"""A camera over a real protocol: MJPEG over HTTP (``multipart/x-mixed-replace``), as IP cameras serve it.

OpenCV's FFMPEG backend opens ``http://HOST:PORT/wrist.mjpg`` like a camera device, so the real camera
driver (``OpenCvCamera`` with ``camera.source = "url"``) reads it unchanged. One producer thread makes
frames at ``fps`` on the wall clock while at least one client watches (no client, no rendering), encodes
each once as JPEG and publishes it; every client thread sends the newest frame it has not sent yet and
skips the rest, so a slow client gets fresh frames late rather than a growing queue of old ones.
``paused`` stops new frames (the clients stay connected): a camera that stalls.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from collections.abc import Callable

import cv2
import numpy as np

from app.errors import ConfigError

log = logging.getLogger(__name__)

STREAM_PATH = "/wrist.mjpg"
BOUNDARY = "wristframe"
REQUEST_TIMEOUT_S = 2.0  # a client must send its request this soon after connecting
SEND_TIMEOUT_S = 2.0  # a client that takes no data this long is dropped
SEND_BUFFER_BYTES = 64 * 1024  # a few frames at most wait in the kernel for a slow client
WAIT_POLL_S = 0.25  # how often idle threads look at the stop flag

Producer = Callable[[], np.ndarray]  # -> (H, W, 3) uint8 RGB


class MjpegStreamServer:
    """Serves frames from ``produce_rgb`` (called in the producer thread only) on ``address:port``."""

    def __init__(
        self,
        address: str,
        port: int,
        fps: float,
        produce_rgb: Producer,
        *,
        jpeg_quality: int = 90,
        on_producer_exit: Callable[[], None] | None = None,
    ) -> None:
        if fps <= 0:
            raise ConfigError(f"camera stream fps {fps} must be > 0")
        self.address, self.port = address, int(port)
        self.period_s = 1.0 / float(fps)
        self._produce = produce_rgb
        self._quality = int(jpeg_quality)
        self._on_producer_exit = on_producer_exit
        self._cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._seq = 0
        self._clients = 0
        self._paused = False
        self._stop = threading.Event()
        self._listener: socket.socket | None = None
        self._producer: threading.Thread | None = None
        self.frames_produced = 0
        self.producer_errors = 0

    @property
    def url(self) -> str:
        return f"http://{self.address}:{self.port}{STREAM_PATH}"

    # --- lifetime ---------------------------------------------------------------------------------------

    def bind(self) -> MjpegStreamServer:
        """Take the port now (ConfigError when taken), so a start-up fails before anything runs."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.address, self.port))
        except OSError as exc:
            sock.close()
            raise ConfigError(
                f"cannot serve the camera stream on {self.address}:{self.port} ({exc.strerror}): another "
                f"program holds it; choose another --camera-port, or 0 for no camera stream"
            ) from exc
        sock.listen(4)
        sock.settimeout(WAIT_POLL_S)
        self.port = sock.getsockname()[1]
        self._listener = sock
        return self

    def start(self) -> MjpegStreamServer:
        if self._listener is None:
            self.bind()
        threading.Thread(target=self._accept_loop, name="camera-accept", daemon=True).start()
        self._producer = threading.Thread(target=self._produce_loop, name="camera-producer", daemon=True)
        self._producer.start()
        log.info("camera stream on %s at %.1f fps", self.url, 1.0 / self.period_s)
        return self

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._listener is not None:
            self._listener.close()
        if self._producer is not None and self._producer is not threading.current_thread():
            self._producer.join(timeout=2.0)  # a render in flight finishes before the scene goes away

    def set_paused(self, paused: bool) -> None:
        with self._cond:
            self._paused = bool(paused)
            self._cond.notify_all()

    def stats(self) -> dict[str, object]:
        with self._cond:
            return {
                "url": self.url,
                "clients": self._clients,
                "paused": self._paused,
                "frames": self.frames_produced,
                "errors": self.producer_errors,
            }

    # --- producer ---------------------------------------------------------------------------------------

    def _wanted(self) -> bool:
        return self._clients > 0 and not self._paused and not self._stop.is_set()

    def _produce_loop(self) -> None:
        next_s = time.monotonic()
        try:
            while not self._stop.is_set():
                with self._cond:
                    if not self._wanted():
                        self._cond.wait(WAIT_POLL_S)
                        next_s = time.monotonic()  # a (re)start: no burst of missed frames
                        continue
                delay = next_s - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    break
                now = time.monotonic()
                next_s = now + self.period_s if now - next_s > self.period_s else next_s + self.period_s
                self._publish_one()
        finally:
            if self._on_producer_exit is not None:
                self._on_producer_exit()

    def _publish_one(self) -> None:
        try:
            rgb = self._produce()
            ok, jpeg = cv2.imencode(
                ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, self._quality]
            )
        except Exception:  # a failed render must not end the stream: log and try the next tick
            self.producer_errors += 1
            log.exception("camera stream: producing a frame failed")
            return
        if not ok:
            self.producer_errors += 1
            return
        with self._cond:
            self._jpeg, self._seq = jpeg.tobytes(), self._seq + 1
            self.frames_produced += 1
            self._cond.notify_all()

    # --- clients ----------------------------------------------------------------------------------------

    def _accept_loop(self) -> None:
        listener = self._listener
        assert listener is not None  # start() binds before it starts this loop
        while not self._stop.is_set():
            try:
                conn, peer = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                break  # the listener was closed
            client = threading.Thread(target=self._serve_client, args=(conn, peer), daemon=True)
            client.start()

    def _serve_client(self, conn: socket.socket, peer) -> None:
        with conn:
            conn.settimeout(REQUEST_TIMEOUT_S)
            try:
                path = _read_request_path(conn)
            except (OSError, ValueError) as exc:
                log.debug("camera stream: bad request from %s: %s", peer, exc)
                return
            if path.split("?", 1)[0] != STREAM_PATH:
                _send_quietly(conn, _http_error(404, f"no stream at {path}; the camera is at {STREAM_PATH}"))
                return
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
            conn.settimeout(SEND_TIMEOUT_S)
            with self._cond:
                self._clients += 1
                self._cond.notify_all()
            log.info("camera stream: client %s connected", peer)
            try:
                self._stream_to(conn)
            except OSError as exc:
                log.info("camera stream: client %s left (%s)", peer, exc)
            finally:
                with self._cond:
                    self._clients -= 1

    def _stream_to(self, conn: socket.socket) -> None:
        conn.sendall(
            b"HTTP/1.0 200 OK\r\nServer: ur-emulator-camera\r\nCache-Control: no-cache\r\n"
            b"Connection: close\r\nContent-Type: multipart/x-mixed-replace; boundary="
            + BOUNDARY.encode()
            + b"\r\n\r\n"
        )
        sent_seq = self._seq
        while not self._stop.is_set():
            with self._cond:
                if self._seq <= sent_seq:
                    self._cond.wait(WAIT_POLL_S)  # woken by the next frame or by close()
                    continue
                jpeg, sent_seq = self._jpeg, self._seq
            if jpeg is None or self._stop.is_set():
                continue
            header = (
                f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n\r\n"
            ).encode()
            conn.sendall(header + jpeg + b"\r\n")


def _read_request_path(conn: socket.socket) -> str:
    """The path of an HTTP GET (headers are read and ignored)."""
    data = b""
    while b"\r\n\r\n" not in data and b"\n\n" not in data:
        chunk = conn.recv(4096)
        if not chunk:
            raise ValueError("connection closed before the request ended")
        data += chunk
        if len(data) > 16384:
            raise ValueError("request headers too long")
    words = data.split(b"\n", 1)[0].decode("latin-1").split()
    if len(words) < 2 or words[0] != "GET":
        raise ValueError(f"not an HTTP GET: {words!r}")
    return words[1]


def _http_error(code: int, text: str) -> bytes:
    reason = {404: "Not Found"}.get(code, "Error")
    body = (text + "\n").encode()
    return (
        f"HTTP/1.0 {code} {reason}\r\nContent-Type: text/plain\r\nContent-Length: {len(body)}\r\n\r\n"
    ).encode() + body


def _send_quietly(conn: socket.socket, data: bytes) -> None:
    with contextlib.suppress(OSError):  # the client may be gone already
        conn.sendall(data)
