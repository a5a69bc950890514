"""A child process for the durability tests: appends labels and acknowledges each one.

``python -m tests.store.db_writer DB OPERATOR COUNT`` labels the database's candidates round
robin and prints ``<event id> <candidate id>`` on stdout (flushed) after each ``append_label``
has returned, i.e. after the commit. COUNT 0 means: until killed.
"""

from __future__ import annotations

import itertools
import sys

from store.db import LabelStore


def main(path: str, operator: str, count: int) -> int:
    store = LabelStore.open(path, create=False)
    ids = [r[0] for r in store.db.execute("SELECT id FROM candidates ORDER BY id").fetchall()]
    labels = itertools.cycle(("feasible", "infeasible", "skip"))
    steps = itertools.count() if count == 0 else range(count)
    for k in steps:
        event = store.append_label(ids[k % len(ids)], next(labels), operator, note=f"{operator}-{k}")
        sys.stdout.write(f"{event.id} {event.candidate_id}\n")
        sys.stdout.flush()
    store.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], int(sys.argv[3])))
