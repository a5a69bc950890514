"""The schema as numbered sqlite-utils migrations, and the check that refuses newer databases.

Each migration runs in its own transaction together with its record in ``_sqlite_migrations``
(sqlite-utils ``Migrations``); :func:`migrate` applies the pending ones, so applying twice is a
no-op. ``PRAGMA user_version`` mirrors the number of applied migrations for quick inspection
with the ``sqlite3`` shell.

Derived state is never stored: the current label of a candidate per operator
(``operator_labels``), overall (``candidate_labels``) and the disagreements
(``label_disagreements``) are views over the append-only ``label_events``.
"""

from __future__ import annotations

from pathlib import Path

from sqlite_utils import Database, Migrations

from store.db.errors import SchemaVersionError

MIGRATION_SET = "binpick"
migrations = Migrations(MIGRATION_SET)

_M001 = """
CREATE TABLE scenes (
    scene_id     TEXT PRIMARY KEY,
    path         TEXT NOT NULL,
    format       TEXT NOT NULL,
    content_hash TEXT NOT NULL CHECK (length(content_hash) = 64),
    capture      TEXT,
    camera       TEXT NOT NULL CHECK (json_valid(camera)),
    width        INTEGER NOT NULL CHECK (width > 0),
    height       INTEGER NOT NULL CHECK (height > 0),
    size_bytes   INTEGER,
    added_at     TEXT NOT NULL
);
CREATE INDEX scenes_content_hash ON scenes (content_hash);

CREATE TABLE sampler_params (
    id     INTEGER PRIMARY KEY,
    sha256 TEXT NOT NULL UNIQUE,
    params TEXT NOT NULL CHECK (json_valid(params))
);

CREATE TABLE candidates (
    id         INTEGER PRIMARY KEY,
    scene_id   TEXT NOT NULL REFERENCES scenes (scene_id),
    sampler_id INTEGER REFERENCES sampler_params (id),
    c1_u REAL NOT NULL, c1_v REAL NOT NULL, c2_u REAL NOT NULL, c2_v REAL NOT NULL,
    c1_x REAL NOT NULL, c1_y REAL NOT NULL, c1_z REAL NOT NULL,
    c2_x REAL NOT NULL, c2_y REAL NOT NULL, c2_z REAL NOT NULL,
    center_u REAL NOT NULL, center_v REAL NOT NULL,
    center_x REAL NOT NULL, center_y REAL NOT NULL, center_z REAL NOT NULL,
    angle_rad REAL NOT NULL,
    width_m   REAL NOT NULL,
    width_px  REAL NOT NULL,
    finger_px REAL NOT NULL,
    quality   REAL NOT NULL,
    neg_quality REAL GENERATED ALWAYS AS (-quality) VIRTUAL  -- ascending key of "best first"
);
CREATE INDEX candidates_scene_quality ON candidates (scene_id, neg_quality, id);
CREATE INDEX candidates_quality ON candidates (neg_quality, id);

CREATE TABLE label_events (
    id              INTEGER PRIMARY KEY AUTOINCREMENT,
    candidate_id    INTEGER NOT NULL REFERENCES candidates (id),
    label           TEXT NOT NULL,
    operator        TEXT NOT NULL CHECK (length(operator) > 0),
    created_at      TEXT NOT NULL CHECK (created_at GLOB '[0-9][0-9][0-9][0-9]-[0-9][0-9]-[0-9][0-9]T*Z'),
    source          TEXT NOT NULL CHECK (source IN ('human', 'robot', 'import', 'synthetic')),
    model_version   TEXT,
    note            TEXT,
    failure_cause   TEXT,
    undoes_event_id INTEGER UNIQUE REFERENCES label_events (id),
    CHECK ((undoes_event_id IS NULL AND label IN ('feasible', 'infeasible', 'skip'))
        OR (undoes_event_id IS NOT NULL AND label = 'undo'))
);
CREATE INDEX label_events_candidate_operator ON label_events (candidate_id, operator, created_at);
CREATE INDEX label_events_operator ON label_events (operator, id);

CREATE TRIGGER label_events_no_update BEFORE UPDATE ON label_events
BEGIN SELECT RAISE(ABORT, 'label_events is append-only: append an undo event instead'); END;
CREATE TRIGGER label_events_no_delete BEFORE DELETE ON label_events
BEGIN SELECT RAISE(ABORT, 'label_events is append-only: append an undo event instead'); END;
CREATE TRIGGER label_events_undo_matches BEFORE INSERT ON label_events
WHEN NEW.undoes_event_id IS NOT NULL AND NOT EXISTS (
    SELECT 1 FROM label_events e
    WHERE e.id = NEW.undoes_event_id AND e.candidate_id = NEW.candidate_id
      AND e.operator = NEW.operator AND e.undoes_event_id IS NULL)
BEGIN SELECT RAISE(ABORT, 'an undo must cancel a label event of the same operator and candidate'); END;

-- Counters that change whenever a queue's order or its labelled prefix may have changed; the
-- queue caches where its labelled prefix ends and trusts the cache while these stay the same.
CREATE TABLE epochs (name TEXT PRIMARY KEY, value INTEGER NOT NULL);
CREATE TRIGGER label_events_undo_epoch AFTER INSERT ON label_events WHEN NEW.undoes_event_id IS NOT NULL
BEGIN
    INSERT INTO epochs (name, value) VALUES ('undo', 1) ON CONFLICT (name) DO UPDATE SET value = value + 1;
END;

CREATE VIEW effective_label_events AS
SELECT e.* FROM label_events e
WHERE +e.undoes_event_id IS NULL  -- unary +: never scan the undo index for the NULLs
  AND NOT EXISTS (SELECT 1 FROM label_events u WHERE u.undoes_event_id = e.id);

CREATE VIEW operator_labels AS
SELECT candidate_id, operator, label, event_id, created_at, source, model_version FROM (
    SELECT e.candidate_id, e.operator, e.label, e.id AS event_id, e.created_at, e.source,
           e.model_version,
           row_number() OVER (PARTITION BY e.candidate_id, e.operator
                              ORDER BY e.created_at DESC, e.id DESC) AS recency
    FROM effective_label_events e)
WHERE recency = 1;

CREATE VIEW candidate_labels AS
SELECT candidate_id,
       CASE WHEN sum(label = 'feasible') > 0 AND sum(label = 'infeasible') > 0 THEN 'disputed'
            WHEN sum(label = 'feasible') > 0 THEN 'feasible'
            WHEN sum(label = 'infeasible') > 0 THEN 'infeasible'
            ELSE 'skip' END AS label,
       sum(label = 'feasible') AS n_feasible,
       sum(label = 'infeasible') AS n_infeasible,
       sum(label = 'skip') AS n_skip,
       count(*) AS n_operators
FROM operator_labels GROUP BY candidate_id;

CREATE VIEW label_disagreements AS
SELECT o.candidate_id, c.scene_id, o.operator, o.label
FROM operator_labels o
JOIN candidate_labels l ON l.candidate_id = o.candidate_id AND l.label = 'disputed'
JOIN candidates c ON c.id = o.candidate_id
WHERE o.label != 'skip';

CREATE TABLE models (
    version         TEXT PRIMARY KEY,
    checkpoint_path TEXT NOT NULL,
    sha256          TEXT NOT NULL,
    config          TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(config)),
    metrics         TEXT NOT NULL DEFAULT '{}' CHECK (json_valid(metrics)),
    parent_version  TEXT REFERENCES models (version),
    created_at      TEXT NOT NULL
);

CREATE TABLE predictions (
    candidate_id  INTEGER NOT NULL REFERENCES candidates (id),
    model_version TEXT NOT NULL,
    score         REAL NOT NULL CHECK (score >= 0.0 AND score <= 1.0),
    approach_x    REAL,
    approach_y    REAL,
    approach_z    REAL,
    created_at    TEXT NOT NULL,
    uncertainty   REAL GENERATED ALWAYS AS (abs(score - 0.5)) VIRTUAL,  -- queue keys, ascending
    neg_score     REAL GENERATED ALWAYS AS (-score) VIRTUAL,
    PRIMARY KEY (candidate_id, model_version)
);
CREATE INDEX predictions_uncertainty ON predictions (model_version, uncertainty, candidate_id);
CREATE INDEX predictions_score ON predictions (model_version, neg_score, candidate_id);
CREATE INDEX predictions_created ON predictions (created_at);

CREATE TABLE picks (
    id            INTEGER PRIMARY KEY AUTOINCREMENT,
    candidate_id  INTEGER NOT NULL REFERENCES candidates (id),
    model_version TEXT,
    success       INTEGER NOT NULL CHECK (success IN (0, 1)),
    failure_cause TEXT,
    created_at    TEXT NOT NULL,
    notes         TEXT
);
CREATE INDEX picks_candidate ON picks (candidate_id);

CREATE TABLE exports (
    id         INTEGER PRIMARY KEY AUTOINCREMENT,
    what       TEXT NOT NULL,
    path       TEXT NOT NULL,
    sha256     TEXT NOT NULL,
    count      INTEGER NOT NULL,
    created_at TEXT NOT NULL
);
"""


@migrations(name="m001_initial")
def m001_initial(db: Database) -> None:
    """Scenes, candidates, label events and their views, models, predictions, picks, exports."""
    db.executescript(_M001)
    db.execute("PRAGMA user_version = 1")


_M002 = """
-- A covering index: the current label per (candidate, operator) is found without table reads.
CREATE INDEX label_events_current ON label_events (candidate_id, operator, created_at, undoes_event_id, label);
DROP INDEX label_events_candidate_operator;  -- a prefix of the new one

-- The latest effective event per (candidate, operator) by GROUP BY + max() over the covering
-- index (SQLite takes the bare columns from the row holding the maximum), about twice as fast
-- as the window function of m001. The key orders by time, then by append order.
DROP VIEW operator_labels;
CREATE VIEW operator_labels AS
SELECT candidate_id, operator, label, id AS event_id, created_at, source, model_version,
       max(created_at || printf('%020d', id)) AS recency
FROM effective_label_events
GROUP BY candidate_id, operator;
"""


@migrations(name="m002_current_labels_index")
def m002_current_labels_index(db: Database) -> None:
    """Covering index and a faster ``operator_labels`` view."""
    db.executescript(_M002)
    db.execute("PRAGMA user_version = 2")


_M003 = """
-- "Anyone" mode: the candidate a browser tab shows is leased to it for a short while, so two
-- operators (in one server process or several) are never served the same candidate. A lease
-- whose time has passed is free again (its tab closed or its server died). expires_at: Unix
-- time, seconds; holder: one browser tab of one server process.
CREATE TABLE leases (
    candidate_id INTEGER PRIMARY KEY REFERENCES candidates (id),
    holder TEXT NOT NULL,
    expires_at REAL NOT NULL
);
CREATE INDEX leases_holder ON leases (holder);
"""


@migrations(name="m003_leases")
def m003_leases(db: Database) -> None:
    """Short leases on the candidates browser tabs show (the shared "anyone" queue)."""
    db.executescript(_M003)
    db.execute("PRAGMA user_version = 3")


_M004 = """
-- Robot pick logs (binpick picks import). A pick row is one logged attempt: which candidate it
-- executed (matched to a sampled one, or a candidate made from the logged pose: source 'pick'),
-- the pose the gripper took (T_camera_gripper, JSON of 16 numbers, rows), its outcome and cause,
-- and the whole log line as read (record: unknown keys kept). import_key makes a re-import add
-- nothing: scene + time + approach + attempt + cycle when the line has a time, else its content.
ALTER TABLE picks ADD COLUMN scene_id TEXT REFERENCES scenes (scene_id);
ALTER TABLE picks ADD COLUMN approach TEXT NOT NULL DEFAULT '6dof' CHECK (approach IN ('6dof', '4dof'));
ALTER TABLE picks ADD COLUMN T_camera_gripper TEXT CHECK (T_camera_gripper IS NULL OR json_valid(T_camera_gripper));
ALTER TABLE picks ADD COLUMN width_m REAL;
ALTER TABLE picks ADD COLUMN width_at_close_m REAL;
ALTER TABLE picks ADD COLUMN attempt TEXT;
ALTER TABLE picks ADD COLUMN cycle TEXT;
ALTER TABLE picks ADD COLUMN matched INTEGER CHECK (matched IS NULL OR matched IN (0, 1));
ALTER TABLE picks ADD COLUMN record TEXT CHECK (record IS NULL OR json_valid(record));
ALTER TABLE picks ADD COLUMN log_path TEXT;
ALTER TABLE picks ADD COLUMN log_line INTEGER;
ALTER TABLE picks ADD COLUMN import_key TEXT;
ALTER TABLE picks ADD COLUMN label_event_id INTEGER REFERENCES label_events (id);
ALTER TABLE picks ADD COLUMN cause_set_by TEXT;
CREATE UNIQUE INDEX picks_import_key ON picks (import_key) WHERE import_key IS NOT NULL;
CREATE INDEX picks_scene ON picks (scene_id, id);

-- where a candidate came from: the sampler, or a robot's logged pose that matched none
ALTER TABLE candidates ADD COLUMN source TEXT NOT NULL DEFAULT 'sampler' CHECK (source IN ('sampler', 'pick'));

-- the approach a label event judges: NULL (a person's label of the grasp as shown), '6dof' or
-- '4dof' (a robot outcome). A 4-DoF outcome labels the 4-DoF grasp: it is kept in label_events
-- but is no label of the candidate's (6-DoF) grasp, so the current-label views leave it out.
ALTER TABLE label_events ADD COLUMN approach TEXT CHECK (approach IS NULL OR approach IN ('6dof', '4dof'));
DROP INDEX label_events_current;
CREATE INDEX label_events_current ON label_events
    (candidate_id, operator, created_at, undoes_event_id, label, approach);
DROP VIEW effective_label_events;
CREATE VIEW effective_label_events AS
SELECT e.* FROM label_events e
WHERE +e.undoes_event_id IS NULL  -- unary +: never scan the undo index for the NULLs
  AND e.approach IS NOT '4dof'
  AND NOT EXISTS (SELECT 1 FROM label_events u WHERE u.undoes_event_id = e.id);
"""


@migrations(name="m004_pick_logs")
def m004_pick_logs(db: Database) -> None:
    """Pick-log columns of ``picks``, candidate sources, the approach a label event judges."""
    db.executescript(_M004)
    db.execute("PRAGMA user_version = 4")


def known_migrations() -> list[str]:
    """Names of the migrations this version of binpick knows, in order."""
    return [m.name for m in migrations.pending(Database(memory=True))]


def check_not_newer(db: Database, path: Path | str) -> None:
    """Raise :class:`SchemaVersionError` if ``db`` has migrations this binpick does not know."""
    known = set(known_migrations())
    unknown = [m.name for m in migrations.applied(db) if m.name not in known]
    user_version = db.execute("PRAGMA user_version").fetchone()[0]
    if unknown or user_version > len(known):
        version = max(user_version, len(known) + len(unknown))
        raise SchemaVersionError(
            f"{path}: database schema version {version} was written by a newer binpick "
            f"(this one knows up to {len(known)}); upgrade binpick to open it"
        )


def migrate(db: Database, path: Path | str) -> list[str]:
    """Apply pending migrations (after the newer-schema check); returns the names applied now."""
    check_not_newer(db, path)
    pending = [m.name for m in migrations.pending(db)]
    if pending:
        migrations.apply(db)
    return pending
