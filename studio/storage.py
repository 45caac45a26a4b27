"""The studio's store: designs, posterior summaries shown, proposals, studies, participants, steps.

One SQLite file in WAL mode, with two connections shared by every thread: one writes (behind a
lock; the studio's writes are small and few), one reads (behind its own lock; WAL readers never wait
for the writer). Every write is its own committed transaction with ``synchronous=FULL``, so once a
method returns, the row is on disk: a SIGKILL of the studio afterwards loses nothing that was
answered. Writes wait for the disk: async callers run them on a thread (asyncio.to_thread).

Tokens are stored as their sha256 hex digest only; a lookup hashes the token presented, finds the
row by digest and compares the digests again in constant time.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import logging
import secrets
import sqlite3
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

logger = logging.getLogger(__name__)

# Bump with a migration in _MIGRATIONS whenever a table changes.
SCHEMA_VERSION = 1

_MIGRATIONS: dict[int, str] = {
    1: """
    CREATE TABLE designs (
        design_id TEXT PRIMARY KEY,
        owner TEXT NOT NULL,
        created_at REAL NOT NULL
    );
    CREATE TABLE rounds (
        design_id TEXT NOT NULL,
        version INTEGER NOT NULL,
        summary TEXT NOT NULL,
        created_at REAL NOT NULL,
        PRIMARY KEY (design_id, version)
    );
    CREATE TABLE proposals (
        seq INTEGER PRIMARY KEY AUTOINCREMENT,
        design_id TEXT NOT NULL,
        proposal TEXT NOT NULL,
        created_at REAL NOT NULL
    );
    CREATE INDEX proposals_by_design ON proposals (design_id, seq);
    CREATE TABLE studies (
        study_id TEXT PRIMARY KEY,
        name TEXT NOT NULL,
        config TEXT NOT NULL,
        created_at REAL NOT NULL
    );
    CREATE TABLE participants (
        participant_id TEXT PRIMARY KEY,
        study_id TEXT NOT NULL REFERENCES studies (study_id),
        position INTEGER NOT NULL,
        token_sha256 TEXT NOT NULL UNIQUE,
        acquisitions TEXT NOT NULL,
        created_at REAL NOT NULL,
        UNIQUE (study_id, position)
    );
    CREATE TABLE blocks (
        participant_id TEXT NOT NULL REFERENCES participants (participant_id),
        block INTEGER NOT NULL,
        design_id TEXT NOT NULL,
        PRIMARY KEY (participant_id, block)
    );
    CREATE TABLE steps (
        participant_id TEXT NOT NULL REFERENCES participants (participant_id),
        step_index INTEGER NOT NULL,
        kind TEXT NOT NULL,
        block INTEGER NOT NULL,
        round INTEGER NOT NULL,
        design_id TEXT,
        environment_id TEXT,
        started_at REAL NOT NULL,
        ended_at REAL,
        PRIMARY KEY (participant_id, step_index)
    );
    CREATE TABLE answers (
        participant_id TEXT NOT NULL,
        step_index INTEGER NOT NULL,
        design_id TEXT NOT NULL,
        version INTEGER NOT NULL,
        environment_id TEXT NOT NULL,
        proxy TEXT NOT NULL,
        created_at REAL NOT NULL,
        PRIMARY KEY (participant_id, step_index)
    );
    CREATE TABLE ratings (
        participant_id TEXT NOT NULL,
        step_index INTEGER NOT NULL,
        design_id TEXT NOT NULL,
        environment_id TEXT NOT NULL,
        ratings TEXT NOT NULL,
        created_at REAL NOT NULL,
        PRIMARY KEY (participant_id, step_index)
    );
    CREATE TABLE evaluations (
        design_id TEXT NOT NULL,
        version INTEGER NOT NULL,
        num_deploy_tasks INTEGER NOT NULL,
        result TEXT NOT NULL,
        PRIMARY KEY (design_id, version, num_deploy_tasks)
    );
    """,
}


def hash_token(token: str) -> str:
    """The sha256 hex digest a token is stored as."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def new_token() -> str:
    """A fresh random token (32 bytes, URL-safe)."""
    return secrets.token_urlsafe(32)


@dataclass(frozen=True)
class Participant:
    """One participant of a study: ``acquisitions`` is their block order (block 1 first)."""

    participant_id: str
    study_id: str
    position: int
    acquisitions: tuple[str, ...]
    created_at: float


@dataclass(frozen=True)
class StudyRow:
    """A stored study: ``config`` is the study's settings as given (JSON object)."""

    study_id: str
    name: str
    config: dict[str, Any]
    created_at: float


@dataclass(frozen=True)
class StepRow:
    """One step of a participant; ``ended_at`` is None while it is the current step."""

    participant_id: str
    step_index: int
    kind: str
    block: int
    round: int
    design_id: str | None
    environment_id: str | None
    started_at: float
    ended_at: float | None


@dataclass(frozen=True)
class AnswerRow:
    """A proxy a participant submitted at a design step, as the service acknowledged it."""

    participant_id: str
    step_index: int
    design_id: str
    version: int
    environment_id: str
    proxy: dict[str, float]
    created_at: float


@dataclass(frozen=True)
class RatingRow:
    """The ratings (one 1-7 per statement) a participant gave at a rate step."""

    participant_id: str
    step_index: int
    design_id: str
    environment_id: str
    ratings: list[int]
    created_at: float


class StudioStore:
    """The studio's SQLite store at ``path`` (created with its folder when missing); thread-safe."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # One connection writes (behind _lock, which a write holds through its fsync); another reads
        # (behind _read_lock): in WAL mode readers never wait for the writer, so a read on the event
        # loop is never held up by another request's commit on a thread.
        self._lock = threading.RLock()
        self._read_lock = threading.Lock()
        # isolation_level=None: transactions are explicit (BEGIN IMMEDIATE in _write).
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=30.0)
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        # FULL: a commit returns only once the WAL is synced, so acknowledged writes survive.
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute("PRAGMA foreign_keys=ON")
        self._migrate()
        self._reader = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=30.0)
        self._reader.row_factory = sqlite3.Row

    def close(self) -> None:
        """Close the connection (the store is unusable afterwards)."""
        with self._lock, self._read_lock:
            self._reader.close()
            self._db.close()

    @property
    def schema_version(self) -> int:
        """The schema version of the file (PRAGMA user_version)."""
        with self._lock:
            return int(self._db.execute("PRAGMA user_version").fetchone()[0])

    def _migrate(self) -> None:
        with self._lock:
            current = int(self._db.execute("PRAGMA user_version").fetchone()[0])
            if current > SCHEMA_VERSION:
                raise RuntimeError(
                    f"{self.path} has schema version {current}, newer than this studio's {SCHEMA_VERSION}"
                )
            for version in range(current + 1, SCHEMA_VERSION + 1):
                logger.info("migrating %s to schema version %d", self.path, version)
                # executescript commits on its own; it runs the DDL and the version bump as one script.
                self._db.executescript(
                    f"BEGIN IMMEDIATE; {_MIGRATIONS[version]} PRAGMA user_version = {version}; COMMIT;"
                )

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """One committed write transaction (rolled back on an exception)."""
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def _read(self, sql: str, args: Sequence[Any] = ()) -> list[sqlite3.Row]:
        with self._read_lock:
            return list(self._reader.execute(sql, args).fetchall())

    # Designs -------------------------------------------------------------------------------------

    def add_design(self, design_id: str, owner: str) -> None:
        """Record a design (a service session) and its owner: "admin" or a participant id."""
        with self._write() as db:
            db.execute(
                "INSERT OR IGNORE INTO designs (design_id, owner, created_at) VALUES (?, ?, ?)",
                (design_id, owner, time.time()),
            )

    def design_owner(self, design_id: str) -> str | None:
        """The owner of a design, or None for a design the studio does not know."""
        rows = self._read("SELECT owner FROM designs WHERE design_id = ?", (design_id,))
        return str(rows[0]["owner"]) if rows else None

    def designs(self, owner: str | None = None) -> list[tuple[str, str]]:
        """(design_id, owner) of every design (of one owner if given), oldest first."""
        if owner is None:
            rows = self._read("SELECT design_id, owner FROM designs ORDER BY created_at, design_id")
        else:
            rows = self._read(
                "SELECT design_id, owner FROM designs WHERE owner = ? ORDER BY created_at, design_id", (owner,)
            )
        return [(str(r["design_id"]), str(r["owner"])) for r in rows]

    def record_round(self, design_id: str, version: int, summary: dict[str, Any]) -> None:
        """Store the posterior summary shown after the update that made ``version`` (a retry replaces it)."""
        with self._write() as db:
            db.execute(
                "INSERT OR REPLACE INTO rounds (design_id, version, summary, created_at) VALUES (?, ?, ?, ?)",
                (design_id, version, json.dumps(summary), time.time()),
            )

    def rounds(self, design_id: str) -> list[dict[str, Any]]:
        """``[{"version", "summary"}]`` of a design, oldest first."""
        rows = self._read("SELECT version, summary FROM rounds WHERE design_id = ? ORDER BY version", (design_id,))
        return [{"version": int(r["version"]), "summary": json.loads(r["summary"])} for r in rows]

    def record_proposal(self, design_id: str, proposal: dict[str, Any]) -> None:
        """Store a proposal shown for a design (the latest is the design's current proposal)."""
        with self._write() as db:
            db.execute(
                "INSERT INTO proposals (design_id, proposal, created_at) VALUES (?, ?, ?)",
                (design_id, json.dumps(proposal), time.time()),
            )

    def latest_proposal(self, design_id: str) -> dict[str, Any] | None:
        """The design's latest proposal, or None."""
        rows = self._read("SELECT proposal FROM proposals WHERE design_id = ? ORDER BY seq DESC LIMIT 1", (design_id,))
        return dict(json.loads(rows[0]["proposal"])) if rows else None

    def proposals(self, design_id: str) -> list[dict[str, Any]]:
        """Every proposal of a design, oldest first."""
        rows = self._read("SELECT proposal FROM proposals WHERE design_id = ? ORDER BY seq", (design_id,))
        return [dict(json.loads(r["proposal"])) for r in rows]

    # Studies and participants --------------------------------------------------------------------

    def add_study(
        self, study_id: str, name: str, config: dict[str, Any], participants: Sequence[tuple[str, str, Sequence[str]]]
    ) -> None:
        """Store a study with its participants ``(participant_id, token, acquisitions)`` in one transaction.

        The tokens are stored hashed; the caller hands the plain ones out once.
        """
        now = time.time()
        with self._write() as db:
            db.execute(
                "INSERT INTO studies (study_id, name, config, created_at) VALUES (?, ?, ?, ?)",
                (study_id, name, json.dumps(config), now),
            )
            for position, (participant_id, token, acquisitions) in enumerate(participants):
                db.execute(
                    "INSERT INTO participants (participant_id, study_id, position, token_sha256, acquisitions,"
                    " created_at) VALUES (?, ?, ?, ?, ?, ?)",
                    (participant_id, study_id, position, hash_token(token), json.dumps(list(acquisitions)), now),
                )

    def study(self, study_id: str) -> StudyRow | None:
        """A study by id, or None."""
        rows = self._read("SELECT * FROM studies WHERE study_id = ?", (study_id,))
        return _study(rows[0]) if rows else None

    def studies(self) -> list[StudyRow]:
        """Every study, oldest first."""
        return [_study(r) for r in self._read("SELECT * FROM studies ORDER BY created_at, study_id")]

    def study_by_name(self, name: str) -> StudyRow | None:
        """The newest study of that name, or None."""
        rows = self._read("SELECT * FROM studies WHERE name = ? ORDER BY created_at DESC LIMIT 1", (name,))
        return _study(rows[0]) if rows else None

    def participants(self, study_id: str) -> list[Participant]:
        """A study's participants in order."""
        rows = self._read("SELECT * FROM participants WHERE study_id = ? ORDER BY position", (study_id,))
        return [_participant(r) for r in rows]

    def participant(self, participant_id: str) -> Participant | None:
        """A participant by id, or None."""
        rows = self._read("SELECT * FROM participants WHERE participant_id = ?", (participant_id,))
        return _participant(rows[0]) if rows else None

    def participant_by_token(self, token: str) -> Participant | None:
        """The participant whose token this is, or None (digests compared in constant time)."""
        digest = hash_token(token)
        rows = self._read("SELECT * FROM participants WHERE token_sha256 = ?", (digest,))
        if not rows or not hmac.compare_digest(str(rows[0]["token_sha256"]), digest):
            return None
        return _participant(rows[0])

    # Blocks and steps ----------------------------------------------------------------------------

    def block_design(self, participant_id: str, block: int) -> str | None:
        """The design of a participant's block (1-based), or None before it was created."""
        rows = self._read(
            "SELECT design_id FROM blocks WHERE participant_id = ? AND block = ?", (participant_id, block)
        )
        return str(rows[0]["design_id"]) if rows else None

    def block_designs(self, participant_id: str) -> dict[int, str]:
        """block -> design_id of a participant's blocks created so far."""
        rows = self._read("SELECT block, design_id FROM blocks WHERE participant_id = ?", (participant_id,))
        return {int(r["block"]): str(r["design_id"]) for r in rows}

    def set_block_design(self, participant_id: str, block: int, design_id: str) -> str:
        """Attach a design to a block unless it has one; returns the block's design (the first one wins)."""
        with self._write() as db:
            db.execute(
                "INSERT OR IGNORE INTO designs (design_id, owner, created_at) VALUES (?, ?, ?)",
                (design_id, participant_id, time.time()),
            )
            db.execute(
                "INSERT OR IGNORE INTO blocks (participant_id, block, design_id) VALUES (?, ?, ?)",
                (participant_id, block, design_id),
            )
            row = db.execute(
                "SELECT design_id FROM blocks WHERE participant_id = ? AND block = ?", (participant_id, block)
            ).fetchone()
            return str(row["design_id"])

    def current_step(self, participant_id: str) -> StepRow | None:
        """The participant's latest step (None before their first)."""
        rows = self._read(
            "SELECT * FROM steps WHERE participant_id = ? ORDER BY step_index DESC LIMIT 1", (participant_id,)
        )
        return _step(rows[0]) if rows else None

    def steps(self, participant_id: str) -> list[StepRow]:
        """Every step of a participant so far, in order."""
        rows = self._read("SELECT * FROM steps WHERE participant_id = ? ORDER BY step_index", (participant_id,))
        return [_step(r) for r in rows]

    def begin_first_step(self, step: StepRow) -> StepRow:
        """Store a participant's step 0 unless they have one; returns their current step."""
        with self._write() as db:
            exists = db.execute("SELECT 1 FROM steps WHERE participant_id = ?", (step.participant_id,)).fetchone()
            if exists is None:
                _insert_step(db, step)
        current = self.current_step(step.participant_id)
        assert current is not None
        return current

    def advance(
        self,
        participant_id: str,
        expected_step: int,
        next_step: StepRow,
        answer: AnswerRow | None = None,
        rating: RatingRow | None = None,
        ended_at: float | None = None,
    ) -> bool:
        """End step ``expected_step`` (at ``ended_at``, default now), store its answer or rating and begin
        ``next_step``, atomically.

        Returns False (and changes nothing) when ``expected_step`` is not the current step: the caller
        answers 409, and a retry of an answer already taken changes nothing.
        """
        now = time.time() if ended_at is None else ended_at
        with self._write() as db:
            row = db.execute(
                "SELECT step_index, ended_at FROM steps WHERE participant_id = ? ORDER BY step_index DESC LIMIT 1",
                (participant_id,),
            ).fetchone()
            if row is None or int(row["step_index"]) != expected_step or row["ended_at"] is not None:
                return False
            db.execute(
                "UPDATE steps SET ended_at = ? WHERE participant_id = ? AND step_index = ?",
                (now, participant_id, expected_step),
            )
            if answer is not None:
                db.execute(
                    "INSERT INTO answers (participant_id, step_index, design_id, version, environment_id, proxy,"
                    " created_at) VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (
                        answer.participant_id,
                        answer.step_index,
                        answer.design_id,
                        answer.version,
                        answer.environment_id,
                        json.dumps(answer.proxy),
                        now,
                    ),
                )
            if rating is not None:
                db.execute(
                    "INSERT INTO ratings (participant_id, step_index, design_id, environment_id, ratings, created_at)"
                    " VALUES (?, ?, ?, ?, ?, ?)",
                    (
                        rating.participant_id,
                        rating.step_index,
                        rating.design_id,
                        rating.environment_id,
                        json.dumps(rating.ratings),
                        now,
                    ),
                )
            _insert_step(db, next_step)
        return True

    def answers(self, participant_id: str) -> list[AnswerRow]:
        """A participant's answers in step order."""
        rows = self._read("SELECT * FROM answers WHERE participant_id = ? ORDER BY step_index", (participant_id,))
        return [
            AnswerRow(
                participant_id=str(r["participant_id"]),
                step_index=int(r["step_index"]),
                design_id=str(r["design_id"]),
                version=int(r["version"]),
                environment_id=str(r["environment_id"]),
                proxy={str(k): float(v) for k, v in json.loads(r["proxy"]).items()},
                created_at=float(r["created_at"]),
            )
            for r in rows
        ]

    def ratings(self, participant_id: str) -> list[RatingRow]:
        """A participant's ratings in step order."""
        rows = self._read("SELECT * FROM ratings WHERE participant_id = ? ORDER BY step_index", (participant_id,))
        return [
            RatingRow(
                participant_id=str(r["participant_id"]),
                step_index=int(r["step_index"]),
                design_id=str(r["design_id"]),
                environment_id=str(r["environment_id"]),
                ratings=[int(x) for x in json.loads(r["ratings"])],
                created_at=float(r["created_at"]),
            )
            for r in rows
        ]

    # Evaluations (the export's cache) ------------------------------------------------------------

    def cached_evaluation(self, design_id: str, version: int, num_deploy_tasks: int) -> dict[str, Any] | None:
        """A stored Evaluate result of a design's proxy at ``version``, or None."""
        rows = self._read(
            "SELECT result FROM evaluations WHERE design_id = ? AND version = ? AND num_deploy_tasks = ?",
            (design_id, version, num_deploy_tasks),
        )
        return dict(json.loads(rows[0]["result"])) if rows else None

    def cache_evaluation(self, design_id: str, version: int, num_deploy_tasks: int, result: dict[str, Any]) -> None:
        """Store an Evaluate result for :meth:`cached_evaluation`."""
        with self._write() as db:
            db.execute(
                "INSERT OR REPLACE INTO evaluations (design_id, version, num_deploy_tasks, result) VALUES (?, ?, ?, ?)",
                (design_id, version, num_deploy_tasks, json.dumps(result)),
            )


def _insert_step(db: sqlite3.Connection, step: StepRow) -> None:
    db.execute(
        "INSERT INTO steps (participant_id, step_index, kind, block, round, design_id, environment_id, started_at,"
        " ended_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (
            step.participant_id,
            step.step_index,
            step.kind,
            step.block,
            step.round,
            step.design_id,
            step.environment_id,
            step.started_at,
            step.ended_at,
        ),
    )


def _study(r: sqlite3.Row) -> StudyRow:
    return StudyRow(
        study_id=str(r["study_id"]),
        name=str(r["name"]),
        config=dict(json.loads(r["config"])),
        created_at=float(r["created_at"]),
    )


def _participant(r: sqlite3.Row) -> Participant:
    return Participant(
        participant_id=str(r["participant_id"]),
        study_id=str(r["study_id"]),
        position=int(r["position"]),
        acquisitions=tuple(str(a) for a in json.loads(r["acquisitions"])),
        created_at=float(r["created_at"]),
    )


def _step(r: sqlite3.Row) -> StepRow:
    return StepRow(
        participant_id=str(r["participant_id"]),
        step_index=int(r["step_index"]),
        kind=str(r["kind"]),
        block=int(r["block"]),
        round=int(r["round"]),
        design_id=None if r["design_id"] is None else str(r["design_id"]),
        environment_id=None if r["environment_id"] is None else str(r["environment_id"]),
        started_at=float(r["started_at"]),
        ended_at=None if r["ended_at"] is None else float(r["ended_at"]),
    )
