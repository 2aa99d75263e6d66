"""Schema of the mask DB, versioned with ``PRAGMA user_version`` and applied by forward migrations.

Each entry of :data:`MIGRATIONS` takes the DB from version i to i + 1. A DB newer than the code is refused.
"""

from __future__ import annotations

import sqlite3

from traypack.errors import BadInput

MIGRATIONS: list[str] = [
    # v0 -> v1: objects with their footprint and provenance.
    """
    CREATE TABLE objects (
        id                 INTEGER PRIMARY KEY,
        name               TEXT NOT NULL UNIQUE CHECK (length(trim(name)) > 0),
        ycb_id             TEXT,
        prompt             TEXT,
        height_mm          REAL NOT NULL CHECK (height_mm > 0),
        mm_per_px          REAL NOT NULL CHECK (mm_per_px > 0),
        mask_png           BLOB NOT NULL,
        mask_width         INTEGER NOT NULL CHECK (mask_width > 0),
        mask_height        INTEGER NOT NULL CHECK (mask_height > 0),
        area_mm2           REAL NOT NULL CHECK (area_mm2 > 0),
        mask_sha256        TEXT NOT NULL,
        source_sha256      TEXT,
        source_path        TEXT,
        segmenter          TEXT,
        segmenter_settings TEXT NOT NULL DEFAULT '{}',
        created_at         TEXT NOT NULL
    );
    CREATE INDEX objects_ycb_id ON objects (ycb_id);
    """,
    # v1 -> v2: source images kept beside the DB (content-addressed), with capture metadata.
    """
    CREATE TABLE images (
        sha256      TEXT PRIMARY KEY,
        path        TEXT,
        stored_path TEXT,
        width       INTEGER,
        height      INTEGER,
        metadata    TEXT NOT NULL DEFAULT '{}',
        created_at  TEXT NOT NULL
    );
    """,
]

SCHEMA_VERSION = len(MIGRATIONS)


def migrate(conn: sqlite3.Connection) -> int:
    """Bring ``conn`` to :data:`SCHEMA_VERSION`, one migration per transaction; returns the version reached."""
    version = conn.execute("PRAGMA user_version").fetchone()[0]
    if version > SCHEMA_VERSION:
        raise BadInput(
            f"the mask DB has schema version {version}, newer than this traypack understands ({SCHEMA_VERSION})",
            "upgrade traypack",
        )
    while version < SCHEMA_VERSION:
        with conn:  # one transaction per step: a failed step leaves the previous version intact
            conn.execute("BEGIN")
            for statement in MIGRATIONS[version].split(";"):
                if statement.strip():
                    conn.execute(statement)
            version += 1
            conn.execute(f"PRAGMA user_version = {version}")
    return version
