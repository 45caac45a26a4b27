"""Durable sessions in SQLite (WAL): configurations, acknowledged updates with their answers,
design-state snapshots (the latest per session) and environment ids. One transaction per
acknowledged update, committed before the answer is sent, so a restart loses nothing that a
client was told."""

from __future__ import annotations

import json
import sqlite3
import threading
from dataclasses import dataclass
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS sessions (
    session_id TEXT PRIMARY KEY,
    owner TEXT NOT NULL,
    config TEXT NOT NULL,
    create_time TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS updates (
    session_id TEXT NOT NULL REFERENCES sessions(session_id) ON DELETE CASCADE,
    version INTEGER NOT NULL,
    request_id TEXT NOT NULL,
    request_hash TEXT NOT NULL,
    request TEXT NOT NULL,
    response BLOB NOT NULL,
    PRIMARY KEY (session_id, version)
);
CREATE UNIQUE INDEX IF NOT EXISTS updates_by_request ON updates(session_id, request_id) WHERE request_id != '';
CREATE TABLE IF NOT EXISTS snapshots (
    session_id TEXT NOT NULL REFERENCES sessions(session_id) ON DELETE CASCADE,
    version INTEGER NOT NULL,
    posterior BLOB NOT NULL,
    PRIMARY KEY (session_id, version)
);
CREATE TABLE IF NOT EXISTS environments (
    session_id TEXT NOT NULL REFERENCES sessions(session_id) ON DELETE CASCADE,
    environment_id TEXT NOT NULL,
    task TEXT NOT NULL,
    PRIMARY KEY (session_id, environment_id)
);
CREATE TABLE IF NOT EXISTS proposals (
    session_id TEXT NOT NULL REFERENCES sessions(session_id) ON DELETE CASCADE,
    version INTEGER NOT NULL,
    acquisition TEXT NOT NULL,
    environment_ids TEXT NOT NULL,
    scores TEXT NOT NULL
);
"""


@dataclass(frozen=True)
class StoredUpdate:
    version: int
    request_id: str
    request_hash: str
    request: dict[str, Any]  # the update's JSON
    response: bytes


@dataclass(frozen=True)
class StoredProposal:
    """One ProposeEnvironment answer, for the reward card's record of the acquisitions used."""

    version: int
    acquisition: str
    environment_ids: list[str]
    scores: list[float]


class Storage:
    """A thread-safe handle on the SQLite file (one connection, serialised by a lock)."""

    def __init__(self, path: str) -> None:
        self._lock = threading.Lock()
        self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")  # an acknowledged update survives power loss
        self._db.execute("PRAGMA foreign_keys=ON")
        self._db.executescript(SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def create_session(
        self,
        session_id: str,
        owner: str,
        config: dict[str, Any],
        create_time: str,
        environments: list[tuple[str, list[float]]],
    ) -> None:
        with self._lock, self._db:
            self._db.execute("BEGIN IMMEDIATE")
            self._db.execute(
                "INSERT INTO sessions VALUES (?, ?, ?, ?)", (session_id, owner, json.dumps(config), create_time)
            )
            self._db.executemany(
                "INSERT INTO environments VALUES (?, ?, ?)",
                [(session_id, env_id, json.dumps(task)) for env_id, task in environments],
            )

    def session(self, session_id: str) -> tuple[str, dict[str, Any], str] | None:
        with self._lock:
            row = self._db.execute(
                "SELECT owner, config, create_time FROM sessions WHERE session_id = ?", (session_id,)
            ).fetchone()
        return None if row is None else (row[0], json.loads(row[1]), row[2])

    def session_ids(self, owner: str) -> list[str]:
        with self._lock:
            rows = self._db.execute(
                "SELECT session_id FROM sessions WHERE owner = ? ORDER BY create_time, session_id", (owner,)
            ).fetchall()
        return [r[0] for r in rows]

    def delete_session(self, session_id: str) -> None:
        with self._lock, self._db:
            self._db.execute("BEGIN IMMEDIATE")
            for table in ("updates", "snapshots", "environments", "proposals", "sessions"):
                self._db.execute(f"DELETE FROM {table} WHERE session_id = ?", (session_id,))

    def updates(self, session_id: str) -> list[StoredUpdate]:
        with self._lock:
            rows = self._db.execute(
                "SELECT version, request_id, request_hash, request, response FROM updates "
                "WHERE session_id = ? ORDER BY version",
                (session_id,),
            ).fetchall()
        return [StoredUpdate(r[0], r[1], r[2], json.loads(r[3]), r[4]) for r in rows]

    def update_by_request(self, session_id: str, request_id: str) -> StoredUpdate | None:
        with self._lock:
            row = self._db.execute(
                "SELECT version, request_id, request_hash, request, response FROM updates "
                "WHERE session_id = ? AND request_id = ?",
                (session_id, request_id),
            ).fetchone()
        return None if row is None else StoredUpdate(row[0], row[1], row[2], json.loads(row[3]), row[4])

    def environments(self, session_id: str) -> list[tuple[str, list[float]]]:
        with self._lock:
            rows = self._db.execute(
                "SELECT environment_id, task FROM environments WHERE session_id = ? "
                "ORDER BY CAST(SUBSTR(environment_id, 5) AS INTEGER)",
                (session_id,),
            ).fetchall()
        return [(r[0], json.loads(r[1])) for r in rows]

    def add_environments(self, session_id: str, environments: list[tuple[str, list[float]]]) -> None:
        with self._lock, self._db:
            self._db.execute("BEGIN IMMEDIATE")
            self._db.executemany(
                "INSERT OR IGNORE INTO environments VALUES (?, ?, ?)",
                [(session_id, env_id, json.dumps(task)) for env_id, task in environments],
            )

    def add_proposal(
        self, session_id: str, proposal: StoredProposal, environments: list[tuple[str, list[float]]]
    ) -> None:
        """A proposal and the environment ids it registered, in one transaction."""
        with self._lock, self._db:
            self._db.execute("BEGIN IMMEDIATE")
            self._db.execute(
                "INSERT INTO proposals VALUES (?, ?, ?, ?, ?)",
                (
                    session_id,
                    proposal.version,
                    proposal.acquisition,
                    json.dumps(proposal.environment_ids),
                    json.dumps(proposal.scores),
                ),
            )
            self._db.executemany(
                "INSERT OR IGNORE INTO environments VALUES (?, ?, ?)",
                [(session_id, env_id, json.dumps(task)) for env_id, task in environments],
            )

    def proposals(self, session_id: str) -> list[StoredProposal]:
        """A session's proposals, oldest first."""
        with self._lock:
            rows = self._db.execute(
                "SELECT version, acquisition, environment_ids, scores FROM proposals "
                "WHERE session_id = ? ORDER BY rowid",
                (session_id,),
            ).fetchall()
        return [StoredProposal(r[0], r[1], json.loads(r[2]), json.loads(r[3])) for r in rows]

    def acknowledge_update(
        self,
        session_id: str,
        update: StoredUpdate,
        snapshot: bytes,
        environments: list[tuple[str, list[float]]],
    ) -> None:
        """The update, its posterior snapshot and any new environment ids, in one transaction."""
        with self._lock, self._db:
            self._db.execute("BEGIN IMMEDIATE")
            self._db.execute(
                "INSERT INTO updates VALUES (?, ?, ?, ?, ?, ?)",
                (
                    session_id,
                    update.version,
                    update.request_id,
                    update.request_hash,
                    json.dumps(update.request),
                    update.response,
                ),
            )
            # Only the latest snapshot is kept: it is what a restart restores.
            self._db.execute("DELETE FROM snapshots WHERE session_id = ? AND version < ?", (session_id, update.version))
            self._db.execute("INSERT INTO snapshots VALUES (?, ?, ?)", (session_id, update.version, snapshot))
            self._db.executemany(
                "INSERT OR IGNORE INTO environments VALUES (?, ?, ?)",
                [(session_id, env_id, json.dumps(task)) for env_id, task in environments],
            )

    def latest_version(self, session_id: str) -> int:
        """The number of acknowledged updates of a session."""
        with self._lock:
            row = self._db.execute("SELECT MAX(version) FROM updates WHERE session_id = ?", (session_id,)).fetchone()
        return int(row[0] or 0)

    def snapshot(self, session_id: str, version: int) -> bytes | None:
        with self._lock:
            row = self._db.execute(
                "SELECT posterior FROM snapshots WHERE session_id = ? AND version = ?", (session_id, version)
            ).fetchone()
        return None if row is None else row[0]
