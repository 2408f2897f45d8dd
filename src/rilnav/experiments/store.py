"""The results store: one SQLite file (WAL mode), written only by the coordinating process.

Tables:
- `results`: one row per (sweep, algo, x, seed), the unique key, with a column per metric of `rilnav eval`,
  the sweep's config hash, the package version, the cell's duration, its start and finish times (UTC, ISO
  8601) and a JSON `details` column (what else the cell reported: e.g. whether RIL's gate was kept).
- `sweeps`: each sweep's configuration (JSON) and its hash; a sweep resumed with another configuration is
  refused, so rows of two configurations never mix.
- `gate_weights`: RIL's mean gate weight w on the RL policy by the number of moving agents near the agent.
- `episodes`: per (sweep, algo, x, seed), the outcome of every test map (JSON of `EpisodeOutcomes.to_dict`),
  which the report's paired comparisons need: every cell plays the same maps. (Added in schema version 2; a
  version-1 database is upgraded when opened for writing, its old cells simply have no episodes.)
The expert and the random policy are rows of the pseudo-sweep "reference" (x = 0).
"""

from __future__ import annotations

import csv
import io
import json
import sqlite3
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import closing, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rilnav.atomic import atomic_write, check_writable
from rilnav.evaluate import METRIC_KEYS

METRICS = METRIC_KEYS
"""The metric columns: the JSON keys of `rilnav eval`."""
KEY = ("sweep", "algo", "x", "seed")
COLUMNS = (*KEY, *METRICS, "config_hash", "version", "duration_seconds", "started_at", "finished_at", "details")
REFERENCE = "reference"
"""The pseudo-sweep holding the expert's and the random policy's rows."""
SCHEMA_VERSION = 2
READABLE_VERSIONS = (1, 2)
"""Schema versions this rilnav opens; version 1 lacks the `episodes` table."""

_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS sweeps (
    sweep TEXT PRIMARY KEY, config_hash TEXT NOT NULL, config TEXT NOT NULL, created_at TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS results (
    sweep TEXT NOT NULL, algo TEXT NOT NULL, x INTEGER NOT NULL, seed INTEGER NOT NULL,
    success_rate REAL, collision_rate REAL, average_reward REAL, time_to_goal_steps REAL,
    time_to_goal_seconds REAL, timeout_rate REAL, episodes INTEGER,
    config_hash TEXT NOT NULL, version TEXT NOT NULL, duration_seconds REAL NOT NULL,
    started_at TEXT NOT NULL, finished_at TEXT NOT NULL, details TEXT NOT NULL DEFAULT '{{}}',
    PRIMARY KEY (sweep, algo, x, seed));
CREATE TABLE IF NOT EXISTS gate_weights (
    sweep TEXT NOT NULL, x INTEGER NOT NULL, seed INTEGER NOT NULL, near_agents INTEGER NOT NULL,
    steps INTEGER NOT NULL, mean_weight REAL NOT NULL,
    PRIMARY KEY (sweep, x, seed, near_agents));
CREATE TABLE IF NOT EXISTS episodes (
    sweep TEXT NOT NULL, algo TEXT NOT NULL, x INTEGER NOT NULL, seed INTEGER NOT NULL, outcomes TEXT NOT NULL,
    PRIMARY KEY (sweep, algo, x, seed));
INSERT OR IGNORE INTO meta VALUES ('schema_version', '{SCHEMA_VERSION}');
"""


class StoreError(ValueError):
    """The database cannot be used (not SQLite, another schema, another sweep configuration)."""


@dataclass(frozen=True)
class GateWeight:
    """RIL's mean gate weight over the `steps` decisions taken with `near_agents` moving agents nearby."""

    sweep: str
    x: int
    seed: int
    near_agents: int
    steps: int
    mean_weight: float


@contextmanager
def _connect(path: Path, create: bool) -> Iterator[sqlite3.Connection]:
    if not create and not path.is_file():
        raise StoreError(f"cannot read results database {path}: no such file")
    if create:
        check_writable(path)
    try:
        with closing(sqlite3.connect(path, timeout=30, isolation_level=None)) as connection:
            connection.row_factory = sqlite3.Row
            tables = {row[0] for row in connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if tables and "meta" not in tables:  # someone else's database: leave it as it is
                raise StoreError(f"{path} is not a rilnav results database (it has the tables "
                                 f"{', '.join(sorted(tables))}): use another file")
            if create:
                connection.execute("PRAGMA journal_mode=WAL")
                connection.executescript(_SCHEMA)
            version = connection.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            if version is None or int(version[0]) not in READABLE_VERSIONS:
                raise StoreError(f"results database {path} has schema version {version and version[0]}, "
                                 f"this rilnav reads {' and '.join(map(str, READABLE_VERSIONS))}")
            if create and int(version[0]) < SCHEMA_VERSION:  # the script above added the new tables
                connection.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),))
            yield connection
    except sqlite3.DatabaseError as error:  # not a database, truncated, locked for too long, ...
        raise StoreError(f"cannot use results database {path}: {error}") from None


class ResultsStore:
    """Reads and writes one results database; every write is one transaction."""

    def __init__(self, path: str | Path, create: bool = True):
        self.path = Path(path)
        with _connect(self.path, create):
            pass
        self._create = create

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        with _connect(self.path, self._create) as connection:
            connection.execute("BEGIN IMMEDIATE")
            try:
                yield connection
            except BaseException:
                connection.execute("ROLLBACK")
                raise
            connection.execute("COMMIT")

    def register_sweep(self, sweep: str, config: Mapping[str, Any], config_hash: str, now: str) -> None:
        """Record the sweep's configuration, or check it matches the one already recorded."""
        with self._transaction() as connection:
            known = connection.execute("SELECT config_hash FROM sweeps WHERE sweep = ?", (sweep,)).fetchone()
            if known is None:
                connection.execute("INSERT INTO sweeps VALUES (?, ?, ?, ?)",
                                   (sweep, config_hash, json.dumps(config, sort_keys=True), now))
            elif known[0] != config_hash:
                raise StoreError(f"results database {self.path} holds sweep {sweep!r} run with another "
                                 f"configuration (hash {known[0]}, now {config_hash}); use another --db")
            else:  # the same configuration, perhaps with more x values or seeds: keep the latest description
                connection.execute("UPDATE sweeps SET config = ? WHERE sweep = ?",
                                   (json.dumps(config, sort_keys=True), sweep))

    def sweep_hashes(self) -> dict[str, str]:
        """Each recorded sweep's config hash."""
        with _connect(self.path, False) as connection:
            return {row["sweep"]: row["config_hash"] for row in connection.execute("SELECT * FROM sweeps")}

    def sweep_configs(self) -> dict[str, dict]:
        with _connect(self.path, False) as connection:
            return {row["sweep"]: json.loads(row["config"]) for row in connection.execute("SELECT * FROM sweeps")}

    def done(self, sweep: str) -> set[tuple[str, int, int]]:
        """The (algo, x, seed) cells of `sweep` already stored."""
        with _connect(self.path, False) as connection:
            rows = connection.execute("SELECT algo, x, seed FROM results WHERE sweep = ?", (sweep,))
            return {(row[0], int(row[1]), int(row[2])) for row in rows}

    def add(self, rows: Sequence[Mapping[str, Any]], gate_weights: Sequence[GateWeight] = ()) -> int:
        """Insert rows (and gate weights, and a row's per-map `outcomes` record when it has one) in one
        transaction; a cell already stored is left as it is. Returns the number of rows inserted."""
        placeholders = ", ".join("?" for _ in COLUMNS)
        values = [tuple(_column(row, name) for name in COLUMNS) for row in rows]
        episodes = [(*(row[key] for key in KEY), json.dumps(row["outcomes"], allow_nan=False))
                    for row in rows if row.get("outcomes") is not None]
        with self._transaction() as connection:
            before = connection.total_changes
            connection.executemany(f"INSERT OR IGNORE INTO results ({', '.join(COLUMNS)}) VALUES ({placeholders})",
                                   values)
            inserted = connection.total_changes - before
            connection.executemany("INSERT OR IGNORE INTO gate_weights VALUES (?, ?, ?, ?, ?, ?)",
                                   [(g.sweep, g.x, g.seed, g.near_agents, g.steps, g.mean_weight)
                                    for g in gate_weights])
            connection.executemany("INSERT OR IGNORE INTO episodes VALUES (?, ?, ?, ?, ?)", episodes)
        return inserted

    def rows(self, sweep: str | None = None) -> list[dict[str, Any]]:
        """Every result row (of one sweep when given), ordered by sweep, algo, x and seed; `details` decoded."""
        query, args = "SELECT * FROM results", ()
        if sweep is not None:
            query, args = query + " WHERE sweep = ?", (sweep,)
        with _connect(self.path, False) as connection:
            found = connection.execute(query + " ORDER BY sweep, algo, x, seed", args).fetchall()
        return [{**dict(row), "details": json.loads(row["details"])} for row in found]

    def episodes(self, sweep: str | None = None) -> dict[tuple[str, str, int, int], dict]:
        """(sweep, algo, x, seed) -> the cell's per-map record (`EpisodeOutcomes.to_dict`); cells stored
        without one (a version-1 database) are absent."""
        query, args = "SELECT * FROM episodes", ()
        if sweep is not None:
            query, args = query + " WHERE sweep = ?", (sweep,)
        with _connect(self.path, False) as connection:
            tables = {row[0] for row in connection.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            found = connection.execute(query, args).fetchall() if "episodes" in tables else []
        return {(row["sweep"], row["algo"], int(row["x"]), int(row["seed"])): json.loads(row["outcomes"])
                for row in found}

    def gate_weights(self, sweep: str | None = None) -> list[GateWeight]:
        query, args = "SELECT * FROM gate_weights", ()
        if sweep is not None:
            query, args = query + " WHERE sweep = ?", (sweep,)
        with _connect(self.path, False) as connection:
            found = connection.execute(query + " ORDER BY sweep, x, seed, near_agents", args).fetchall()
        return [GateWeight(**dict(row)) for row in found]

    def export_csv(self, out: str | Path) -> int:
        """Write every result row as CSV (atomically); returns the number of rows."""
        rows = self.rows()
        path = check_writable(out)
        with atomic_write(path) as file:
            text = _csv_text(rows)
            file.write(text.encode("utf-8"))
        return len(rows)


def _column(row: Mapping[str, Any], name: str) -> Any:
    value = row.get(name)
    if name == "details":
        return json.dumps(value or {}, sort_keys=True, allow_nan=False)
    if value is None and name in (*KEY, "config_hash", "version", "duration_seconds", "started_at", "finished_at"):
        raise ValueError(f"result row {({k: row.get(k) for k in KEY})} has no {name}")
    return value


def _csv_text(rows: Iterable[Mapping[str, Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow(["" if row[name] is None else
                         json.dumps(row[name], sort_keys=True) if name == "details" else row[name]
                         for name in COLUMNS])
    return buffer.getvalue()
