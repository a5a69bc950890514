"""Schema migrations: from empty, twice, refusing newer databases and non-databases."""

from __future__ import annotations

import sqlite3

import pytest

from store.db import LabelStore, SchemaVersionError, StoreError
from store.db.schema import MIGRATION_SET, known_migrations, migrations

TABLES = {"scenes", "sampler_params", "candidates", "label_events", "predictions", "models", "picks", "exports"}
VIEWS = {"effective_label_events", "operator_labels", "candidate_labels", "label_disagreements"}


def test_migrations_from_empty_create_every_table_and_view(tmp_path):
    with LabelStore.open(tmp_path / "a.db") as store:
        assert TABLES <= set(store.db.table_names())
        assert VIEWS <= set(store.db.view_names())
        assert store.schema_version == len(known_migrations()) == store.latest_schema_version()
        assert [m.name for m in migrations.applied(store.db)] == known_migrations()


def test_applying_migrations_twice_is_a_no_op(tmp_path):
    path = tmp_path / "a.db"
    LabelStore.open(path).close()
    with LabelStore.open(path) as store:
        schema = store.db.execute("SELECT sql FROM sqlite_master ORDER BY name").fetchall()
        assert migrations.pending(store.db) == []
        migrations.apply(store.db)
        assert store.db.execute("SELECT sql FROM sqlite_master ORDER BY name").fetchall() == schema
        rows = store.db.execute("SELECT count(*) FROM _sqlite_migrations WHERE migration_set = ?", [MIGRATION_SET])
        assert rows.fetchone()[0] == len(known_migrations())


def test_reopening_keeps_data(tmp_path):
    from tests.store.db_helpers import seeded

    path = tmp_path / "a.db"
    with LabelStore.open(path) as store:
        (c,) = seeded(store, 1, 5)
        store.append_label(c.ids[0], "feasible", "ana")
    with LabelStore.open(path) as store:
        assert store.current_labels(operator="ana") == {int(c.ids[0]): "feasible"}


def test_database_of_a_newer_schema_is_refused_with_one_line(tmp_path):
    path = tmp_path / "a.db"
    LabelStore.open(path).close()
    conn = sqlite3.connect(path)
    conn.execute(
        "INSERT INTO _sqlite_migrations (migration_set, name, applied_at) VALUES (?, 'm999_future', 'x')",
        [MIGRATION_SET],
    )
    conn.execute("PRAGMA user_version = 999")
    conn.commit()
    conn.close()
    with pytest.raises(SchemaVersionError, match="newer binpick") as info:
        LabelStore.open(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_higher_user_version_alone_is_refused(tmp_path):
    path = tmp_path / "a.db"
    LabelStore.open(path).close()
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA user_version = {len(known_migrations()) + 1}")
    conn.close()
    with pytest.raises(SchemaVersionError):
        LabelStore.open(path)


def test_a_file_that_is_not_a_database_is_refused(tmp_path):
    path = tmp_path / "notes.db"
    path.write_text("these are not the pages you are looking for" * 100)
    with pytest.raises(StoreError, match=r"notes\.db"):
        LabelStore.open(path)


def test_missing_file_without_create_is_refused(tmp_path):
    with pytest.raises(StoreError, match="binpick db init"):
        LabelStore.open(tmp_path / "none.db", create=False)
    assert not (tmp_path / "none.db").exists()


def test_pragmas_are_durable_wal(tmp_path):
    with LabelStore.open(tmp_path / "a.db") as store:
        assert store.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert store.db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
        assert store.db.execute("PRAGMA foreign_keys").fetchone()[0] == 1
        assert store.integrity_check() == "ok"
        assert store.durability() == {"journal_mode": "wal", "synchronous": "FULL"}
    with LabelStore.open(tmp_path / "b.db", synchronous="NORMAL") as store:
        assert store.durability() == {"journal_mode": "wal", "synchronous": "NORMAL"}


def test_label_events_are_append_only(tmp_path):
    from tests.store.db_helpers import seeded

    with LabelStore.open(tmp_path / "a.db") as store:
        (c,) = seeded(store, 1, 3)
        event = store.append_label(c.ids[0], "feasible", "ana")
        for sql in ("UPDATE label_events SET label = 'infeasible'", "DELETE FROM label_events"):
            with pytest.raises(sqlite3.IntegrityError, match="append-only"):
                store.db.execute(sql)
        assert store.event(event.id) == event


def test_an_older_database_is_upgraded_in_place_keeping_its_labels(tmp_path):
    from sqlite_utils import Database

    from tests.store.db_helpers import seeded

    path = tmp_path / "old.db"
    names = known_migrations()
    db = Database(path)
    migrations.apply(db, stop_before=names[1:])
    assert db.execute("PRAGMA user_version").fetchone()[0] == 1
    db.close()
    with LabelStore.open(path) as store:  # applies the rest
        assert store.schema_version == len(names)
        (c,) = seeded(store, 1, 3)
        store.append_label(c.ids[0], "infeasible", "ana")
        assert store.current_labels() == {int(c.ids[0]): "infeasible"}


def test_a_corrupt_page_found_after_opening_is_one_store_error(tmp_path):
    from tests.store.db_helpers import seeded

    path = tmp_path / "a.db"
    with LabelStore.open(path) as store:
        seeded(store, 3, 200)
    raw = bytearray(path.read_bytes())
    for offset in range(len(raw) * 6 // 10, len(raw), 7):  # the last pages: data, not the schema
        raw[offset] ^= 0xFF
    path.write_bytes(bytes(raw))
    with LabelStore.open(path) as store, pytest.raises(StoreError, match="database error") as info:
        store.stats()
    assert str(path) in str(info.value) and "\n" not in str(info.value)
