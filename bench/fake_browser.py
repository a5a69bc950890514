"""A minimal stand-in for a browser tab (tests, benchmarks): a websocket client speaking viser's protocol.

viser counts a client as connected once it has reported its camera; this client does that,
then reads (and drops) everything the server sends, so server-side tests get real
``ClientHandle`` objects without Chromium. viser has no public Python client, so this uses its
private ``_messages`` module (the version is pinned by the lock file).
"""

from __future__ import annotations

import threading
import time

import msgspec
import viser
from viser._messages import ViewerCameraMessage
from websockets.sync.client import ClientConnection, connect

from viewer.app import BinpickApp, ClientView


class FakeBrowser:
    def __init__(self, port: int, position: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> None:
        self.ws: ClientConnection = connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,  # type: ignore[list-item]
        )
        self.received = 0
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()
        self.send_camera(position)

    def send_camera(
        self, position: tuple[float, float, float], look_at: tuple[float, float, float] = (0, 0, 0)
    ) -> None:
        message = ViewerCameraMessage(
            wxyz=(0.0, 1.0, 0.0, 0.0),
            position=position,
            fov=1.0,
            near=0.01,
            far=100.0,
            image_height=800,
            image_width=1280,
            look_at=look_at,
            up_direction=(0.0, 0.0, 1.0),
        )
        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def _drain(self) -> None:
        try:
            while True:
                self.ws.recv()
                self.received += 1
        except Exception:
            return

    def close(self) -> None:
        self.ws.close()


def wait_for_views(app: BinpickApp, n: int, timeout_s: float = 20.0) -> list[ClientView]:
    """Block until ``n`` clients of ``app`` are connected and built; returns their views."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        views = app.ready_views()
        if len(views) >= n:
            return views
        time.sleep(0.02)
    raise TimeoutError(f"{n} client(s) did not connect within {timeout_s} s")
