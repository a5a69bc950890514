"""A fake browser tab that keeps every message the server sends it (decoded), for tests on what reaches a page.

viser's wire format (``viser.infra._infra``): 8 bytes msgpack size, 8 bytes compressed size, the
zstd-compressed msgpack batch, then the batch's numpy arrays raw, each 8-byte aligned; a message
names an array by a ``{"__binary_index": i, "dtype": ...}`` placeholder, decoded here to the array.
"""

from __future__ import annotations

import threading

import msgspec
import numpy as np
import zstandard

from bench.fake_browser import FakeBrowser


class RecordingBrowser(FakeBrowser):
    def __init__(self, port: int) -> None:
        self.messages: list[dict] = []
        #: the messages of each websocket frame, in order (what the page applies as one batch)
        self.frames: list[list[dict]] = []
        self._messages_lock = threading.Lock()
        super().__init__(port)

    def _drain(self) -> None:
        decompress = zstandard.ZstdDecompressor()
        try:
            while True:
                raw = self.ws.recv()
                self.received += 1
                if not isinstance(raw, bytes) or len(raw) < 16:
                    continue
                size = int.from_bytes(raw[:8], "little")
                compressed = int.from_bytes(raw[8:16], "little")
                inner = decompress.decompress(raw[16 : 16 + compressed], max_output_size=size)
                batch = msgspec.msgpack.decode(inner)
                arrays = _binary_buffers(raw, 16 + compressed, batch.get("binaryBufferLengths", ()))
                frame = [_with_arrays(m, arrays) for m in batch.get("messages", ())]
                with self._messages_lock:
                    self.messages.extend(frame)
                    self.frames.append(frame)
        except Exception:
            return

    def snapshot(self) -> list[dict]:
        with self._messages_lock:
            return list(self.messages)

    def frames_snapshot(self) -> list[list[dict]]:
        with self._messages_lock:
            return list(self.frames)


def _binary_buffers(raw: bytes, start: int, lengths) -> list[bytes]:
    """The raw arrays after the compressed batch, each starting on an 8-byte boundary."""
    out, offset = [], start
    for n in lengths:
        offset += (8 - offset % 8) % 8
        out.append(raw[offset : offset + n])
        offset += n
    return out


def _with_arrays(value, arrays: list[bytes]):
    """``value`` with every binary placeholder replaced by its (flat) numpy array."""
    if isinstance(value, dict):
        if "__binary_index" in value and "dtype" in value:
            return np.frombuffer(arrays[value["__binary_index"]], dtype=np.dtype(value["dtype"]))
        return {k: _with_arrays(v, arrays) for k, v in value.items()}
    if isinstance(value, list):
        return [_with_arrays(v, arrays) for v in value]
    return value


def node_messages(messages: list[dict], name: str) -> list[dict]:
    """The messages (creations, updates, poses) of scene node ``name``, in order."""
    return [m for m in messages if m.get("name") == name]


def markup_strings(messages: list[dict]) -> list[str]:
    """Every markdown or HTML string the page was sent (created or updated)."""
    kinds: dict[str, str] = {}
    out: list[str] = []
    for m in messages:
        kind = m.get("type", "")
        if kind in ("GuiMarkdownMessage", "GuiHtmlMessage"):
            kinds[m["uuid"]] = kind
            props = m.get("props", {})
            out += [props.get("_markdown", ""), props.get("content", "")]
        elif kind == "GuiUpdateMessage" and m.get("uuid") in kinds:
            updates = m.get("updates", {})
            out += [str(updates.get(k, "")) for k in ("_markdown", "content")]
    return [s for s in out if s]


def text_strings(messages: list[dict]) -> list[str]:
    """Every string anywhere in the messages (text elements included)."""
    out: list[str] = []

    def walk(value: object) -> None:
        if isinstance(value, str):
            out.append(value)
        elif isinstance(value, dict):
            for v in value.values():
                walk(v)
        elif isinstance(value, (list, tuple)):
            for v in value:
                walk(v)

    walk(messages)
    return out
