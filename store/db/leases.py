"""Leases on candidates (the ``leases`` table): the shared queue where each grasp goes to one tab.

A browser tab leases the candidate it shows; a lease lives :data:`LEASE_S` seconds unless the
tab renews it, so a closed tab's candidate returns to the queue by itself.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Sequence

from store.db.core import StoreCore
from store.db.errors import LabelError

#: how long a browser tab's lease on the candidate it shows lasts unless renewed, seconds
LEASE_S = 30.0
#: candidates looked at per query when claiming one
CLAIM_CHUNK = 64


class LeaseMixin(StoreCore):
    """:class:`store.db.LabelStore`'s leases."""

    def claim(self, candidate_ids: Sequence[int], holder: str, ttl_s: float = LEASE_S) -> int | None:
        """Lease to ``holder`` the first of ``candidate_ids`` (in the order given) that nobody has
        labelled and no other holder's live lease holds; returns it, or None when there is none.

        One write transaction, so two holders (in one process or several) never get the same
        candidate while both leases live. On success the holder's other leases are released
        (a tab shows one candidate); expired leases of anyone are dropped.
        """
        ids = [int(i) for i in candidate_ids]
        if not holder:
            raise LabelError("lease holder: expected a non-empty name")

        def take(conn: sqlite3.Connection) -> int | None:
            now = time.time()
            conn.execute("DELETE FROM leases WHERE expires_at <= ?", (now,))
            for start in range(0, len(ids), CLAIM_CHUNK):
                row = conn.execute(
                    "SELECT j.value FROM json_each(?) j WHERE NOT EXISTS (SELECT 1 FROM leases l"
                    " WHERE l.candidate_id = j.value AND l.holder != ?) AND NOT EXISTS (SELECT 1 FROM"
                    " effective_label_events e WHERE e.candidate_id = j.value) ORDER BY j.key LIMIT 1",
                    (json.dumps(ids[start : start + CLAIM_CHUNK]), holder),
                ).fetchone()
                if row is not None:
                    conn.execute("DELETE FROM leases WHERE holder = ?", (holder,))
                    conn.execute(
                        "INSERT INTO leases (candidate_id, holder, expires_at) VALUES (?, ?, ?)",
                        (int(row[0]), holder, now + ttl_s),
                    )
                    return int(row[0])
            return None

        return self._write(take)

    def renew(self, holders: Sequence[str], ttl_s: float = LEASE_S) -> int:
        """Extend the leases of ``holders`` (tabs still open) by ``ttl_s`` from now; returns how many."""
        if not holders:
            return 0

        def extend(conn: sqlite3.Connection) -> int:
            return conn.execute(
                "UPDATE leases SET expires_at = ? WHERE holder IN (SELECT value FROM json_each(?))",
                (time.time() + ttl_s, json.dumps(list(holders))),
            ).rowcount

        return self._write(extend)

    def release(self, holder: str) -> None:
        """Give back ``holder``'s leases (a tab closed or left the shared queue)."""
        self._write(lambda conn: conn.execute("DELETE FROM leases WHERE holder = ?", (holder,)))

    def leases(self) -> dict[int, str]:
        """Live leases: candidate id -> holder."""
        return dict(self._read("SELECT candidate_id, holder FROM leases WHERE expires_at > ?", (time.time(),)))
