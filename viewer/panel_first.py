"""The panel before the 3D scene: a key press's GUI messages leave in a websocket frame of their own.

viser's page (``client/src/messageQueue.ts``, ``enqueueMessages``) applies a received frame that
touches only the GUI at once, but holds a frame with any scene message until its next 3D render.
With software WebGL a render of a scene's cloud takes hundreds of milliseconds, so a key press
whose panel text and scene updates share a frame shows the next candidate's id only after that
render. :func:`send_separately` lets what is queued so far go out alone, so the panel (id, score,
hints, crop) is applied on arrival and the highlight, gripper and arrow follow with the render.

viser has no public "send now and wait" call: this reads the client's message buffer (its
message counter and its sender's cursor), private code of the viser version pinned by the lock
file (:data:`viewer.server.VISER_VERSION`); ``tests/viewer/test_panel_first.py`` fails when viser
changes under it. If the buffer is not what it expects, nothing is waited for (the messages may
then share a frame: slower, never wrong).
"""

from __future__ import annotations

import time
from typing import Any

import viser

#: how long a key press waits at most for its panel frame to leave, seconds
SEND_WAIT_S = 0.05


def _buffer(client: viser.ClientHandle) -> Any:
    """The client's outgoing message buffer (viser's ``AsyncMessageBuffer``), or None."""
    connection = getattr(client, "_websock_connection", None)
    get = getattr(connection, "get_message_buffer", None)
    buffer = get() if callable(get) else None
    if buffer is None or not hasattr(buffer, "message_counter") or not hasattr(buffer, "generator_cursors"):
        return None
    return buffer


def send_separately(client: viser.ClientHandle, wait_s: float = SEND_WAIT_S) -> bool:
    """Flush ``client``'s queued messages and wait (up to ``wait_s`` seconds) until its sender has
    taken all of them, so what is queued afterwards goes in a later websocket frame.

    Call it outside ``client.atomic()`` (an atomic block holds every message back). Returns True
    when the sender took them in time, False when it did not (or the buffer is not viser 1.1.1's).
    """
    buffer = _buffer(client)
    if buffer is None:
        return False
    last = buffer.message_counter - 1
    client.flush()
    deadline = time.monotonic() + wait_s
    while buffer.generator_cursors.get(client.client_id, -1) < last:
        if time.monotonic() > deadline:
            return False
        time.sleep(0.0005)
    return True
