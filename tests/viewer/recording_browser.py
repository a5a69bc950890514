"""A fake browser tab that keeps every message the server sends it (decoded), for tests on what reaches a page."""

from __future__ import annotations

import threading

import msgspec
import zstandard

from bench.fake_browser import FakeBrowser


class RecordingBrowser(FakeBrowser):
    def __init__(self, port: int) -> None:
        self.messages: list[dict] = []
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
                with self._messages_lock:
                    self.messages.extend(batch.get("messages", ()))
        except Exception:
            return

    def snapshot(self) -> list[dict]:
        with self._messages_lock:
            return list(self.messages)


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
