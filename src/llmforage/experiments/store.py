"""The results store: one SQLite database per experiment, in WAL mode (docs/design.md, "Results").

Tables: ``meta`` (the experiment file's text and sha256, package and engine versions), ``cells``, ``tasks``
(a batch of trials of one cell and policy, with its status and error), ``trials`` (one row per cell, policy
and seed: deposits, items left, the deposit times, when the goal was reached, the deposits per nest, the
behaviour profile, wall time, status, error),
``decisions`` (every LLM decision of a trial), ``llm_metrics`` (per task) and ``llm_cache`` (model answers,
engine-independent, keyed as :mod:`llmforage.llm.cache` says).

Everything a finished task produced is written in ONE transaction, so a sweep killed at any moment loses at
most the tasks in flight and a resumed sweep neither repeats nor duplicates a trial (``UNIQUE(cell,
policy, seed)``).  Only the sweep's coordinator writes; workers never touch the database.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from llmforage.llm.cache import read_journal

#: 2: ``trials`` gained ``goal_time`` and ``deposits_by_nest``; a version-1 store reads as before (the two
#: are None) and gets the columns when a sweep next writes to it.
SCHEMA_VERSION = 2

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS cells (
    cell INTEGER PRIMARY KEY, label TEXT NOT NULL, robots INTEGER NOT NULL, arena REAL NOT NULL,
    distribution TEXT NOT NULL, resources INTEGER NOT NULL, config_json TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS tasks (
    task TEXT PRIMARY KEY, cell INTEGER NOT NULL REFERENCES cells(cell), policy TEXT NOT NULL,
    seeds TEXT NOT NULL, status TEXT NOT NULL, error TEXT, wall_s REAL, attempts INTEGER NOT NULL,
    finished REAL
);
CREATE TABLE IF NOT EXISTS trials (
    id INTEGER PRIMARY KEY, cell INTEGER NOT NULL REFERENCES cells(cell), policy TEXT NOT NULL,
    seed INTEGER NOT NULL, task TEXT NOT NULL, status TEXT NOT NULL, config_hash TEXT,
    deposited INTEGER, remaining INTEGER, carried INTEGER, items INTEGER, duration REAL,
    pheromones_laid INTEGER, infeasible INTEGER, requests INTEGER, deposit_times TEXT, profile TEXT,
    wall_s REAL, error TEXT, goal_time REAL, deposits_by_nest TEXT, UNIQUE (cell, policy, seed)
);
CREATE TABLE IF NOT EXISTS decisions (
    id INTEGER PRIMARY KEY, trial_id INTEGER NOT NULL REFERENCES trials(id) ON DELETE CASCADE,
    robot INTEGER NOT NULL, decision_index INTEGER NOT NULL, sim_time REAL NOT NULL, event TEXT NOT NULL,
    robot_id TEXT, prompt_version TEXT, prompt TEXT, raw_answer TEXT, action TEXT NOT NULL, rationale TEXT,
    fallback TEXT, infeasible INTEGER, latency_s REAL, wait_s REAL, pheromone INTEGER, tokens_in INTEGER,
    tokens_out INTEGER, backend TEXT, model TEXT, error TEXT, cached INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS llm_metrics (
    task TEXT PRIMARY KEY REFERENCES tasks(task), cell INTEGER NOT NULL, policy TEXT NOT NULL,
    metrics TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS llm_cache (
    key TEXT PRIMARY KEY, fingerprint TEXT NOT NULL, trial_seed INTEGER NOT NULL, answer TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS llm_cache_seed ON llm_cache (trial_seed);
CREATE INDEX IF NOT EXISTS decisions_trial ON decisions (trial_id);
"""

TRIAL_FIELDS = (
    "config_hash", "deposited", "remaining", "carried", "items", "duration", "pheromones_laid",
    "infeasible", "requests", "deposit_times", "profile", "wall_s", "error", "goal_time", "deposits_by_nest",
)  # fmt: skip
#: Columns of ``trials`` added after version 1, with their SQL types (None in the rows of an older store).
ADDED_TRIAL_COLUMNS = (("goal_time", "REAL"), ("deposits_by_nest", "TEXT"))
#: ``trials`` columns stored as JSON.
JSON_TRIAL_FIELDS = ("deposit_times", "profile", "deposits_by_nest")
DECISION_FIELDS = (
    "robot", "decision_index", "sim_time", "event", "robot_id", "prompt_version", "prompt", "raw_answer",
    "action", "rationale", "fallback", "infeasible", "latency_s", "wait_s", "pheromone", "tokens_in",
    "tokens_out", "backend", "model", "error", "cached",
)  # fmt: skip


class StoreMismatchError(ValueError):
    """The store holds another experiment (or was made by another engine) than the one being run."""


class ResultsStore:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(self.path, isolation_level=None, timeout=60.0)
        self.db.row_factory = sqlite3.Row
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.execute("PRAGMA foreign_keys=ON")
        self.db.executescript(SCHEMA)
        self._current = False

    def upgrade(self) -> None:
        """Add the columns added since to a store an older version made, before anything is written to it
        (reading one needs none of them)."""
        if self._current:
            return
        have = {row["name"] for row in self.db.execute("PRAGMA table_info(trials)")}
        missing = [(name, kind) for name, kind in ADDED_TRIAL_COLUMNS if name not in have]
        if missing:
            with self.transaction() as db:
                for name, kind in missing:
                    db.execute(f"ALTER TABLE trials ADD COLUMN {name} {kind}")
                db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),))
        self._current = True

    @classmethod
    def open_existing(cls, path: str | Path) -> ResultsStore:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such results store")
        store = cls(path)
        if store.meta().get("schema_version") is None:
            store.close()
            raise StoreMismatchError(f"{path}: not an llmforage results store")
        return store

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        self.db.execute("BEGIN IMMEDIATE")
        try:
            yield self.db
        except BaseException:
            self.db.execute("ROLLBACK")
            raise
        self.db.execute("COMMIT")

    # -- the experiment -----------------------------------------------------------------------------
    def meta(self) -> dict[str, str]:
        return {row["key"]: row["value"] for row in self.db.execute("SELECT key, value FROM meta")}

    def bind(self, meta: dict[str, str], cells: list[dict[str, Any]]) -> bool:
        """Record the experiment in a new store (returns True), or check an existing store holds the same
        experiment and engine (returns False); a mismatch raises :class:`StoreMismatchError`."""
        have = self.meta()
        if have:
            for key, what in (("experiment_sha256", "experiment file"), ("engine", "engine")):
                if have.get(key) != meta[key]:
                    raise StoreMismatchError(
                        f"{self.path} holds results of another {what} ({key} {have.get(key, '?')[:12]}, "
                        f"this run {meta[key][:12]}); run with --new to start a new store (the old one is "
                        "kept beside it)"
                    )
            self.upgrade()  # the same experiment and engine: the sweep goes on writing here
            return False
        with self.transaction() as db:
            db.executemany(
                "INSERT INTO meta (key, value) VALUES (?, ?)",
                [*meta.items(), ("schema_version", str(SCHEMA_VERSION)), ("created", str(time.time()))],
            )
            db.executemany(
                "INSERT INTO cells (cell, label, robots, arena, distribution, resources, config_json) "
                "VALUES (:cell, :label, :robots, :arena, :distribution, :resources, :config_json)",
                cells,
            )
        return True

    # -- resuming -----------------------------------------------------------------------------------
    def finished(self) -> set[tuple[int, str, int]]:
        """(cell, policy, seed) of every trial that finished."""
        rows = self.db.execute("SELECT cell, policy, seed FROM trials WHERE status = 'ok'")
        return {(r["cell"], r["policy"], r["seed"]) for r in rows}

    def import_journals(self, folder: Path) -> int:
        """Answers journaled by unfinished tasks (a killed sweep) into the cache; returns the count."""
        if not folder.is_dir():
            return 0
        count = 0
        for journal in sorted(folder.glob("*.jsonl")):
            rows = read_journal(journal)
            with self.transaction() as db:
                for row in rows:
                    cur = db.execute(
                        "INSERT OR IGNORE INTO llm_cache (key, fingerprint, trial_seed, answer) "
                        "VALUES (?, ?, ?, ?)",
                        (row["key"], row["fingerprint"], row["trial_seed"], json.dumps(row["answer"])),
                    )
                    count += cur.rowcount
            journal.unlink()
        return count

    def cached_answers(self, seeds: Iterable[int]) -> dict[str, dict[str, Any]]:
        seeds = sorted({int(s) for s in seeds})
        if not seeds:
            return {}
        marks = ",".join("?" * len(seeds))
        rows = self.db.execute(f"SELECT key, answer FROM llm_cache WHERE trial_seed IN ({marks})", seeds)
        return {r["key"]: json.loads(r["answer"]) for r in rows}

    def copy_cache_from(self, other: Path) -> int:
        """Carry the model answers of an old store over (its trials are not)."""
        self.db.execute("ATTACH DATABASE ? AS old", (str(other),))
        try:
            with self.transaction() as db:
                cur = db.execute("INSERT OR IGNORE INTO main.llm_cache SELECT * FROM old.llm_cache")
                count = cur.rowcount
        finally:
            self.db.execute("DETACH DATABASE old")
        return count

    # -- writing a finished task --------------------------------------------------------------------
    def write_task(self, result: Any) -> None:
        """Everything one task produced, in one transaction (see experiments.tasks.TaskResult)."""
        self.upgrade()
        with self.transaction() as db:
            db.execute(
                "INSERT INTO tasks (task, cell, policy, seeds, status, error, wall_s, attempts, finished) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, 1, ?) ON CONFLICT(task) DO UPDATE SET "
                "status = excluded.status, error = excluded.error, wall_s = excluded.wall_s, "
                "attempts = tasks.attempts + 1, "
                "finished = excluded.finished",
                (result.task, result.cell, result.policy, json.dumps(list(result.seeds)), result.status,
                 result.error, result.wall_s, time.time()),
            )  # fmt: skip
            for trial in result.trials:
                db.execute(
                    "DELETE FROM trials WHERE cell = ? AND policy = ? AND seed = ? AND status != 'ok'",
                    (result.cell, result.policy, trial["seed"]),
                )
                cur = db.execute(
                    "INSERT INTO trials (cell, policy, seed, task, status, "
                    + ", ".join(TRIAL_FIELDS)
                    + ") VALUES (?, ?, ?, ?, ?, "
                    + ", ".join("?" * len(TRIAL_FIELDS))
                    + ")",
                    (result.cell, result.policy, trial["seed"], result.task, trial["status"],
                     *(_sql(trial.get(f)) for f in TRIAL_FIELDS)),
                )  # fmt: skip
                trial_id = cur.lastrowid
                db.executemany(
                    "INSERT INTO decisions (trial_id, "
                    + ", ".join(DECISION_FIELDS)
                    + ") VALUES (?, "
                    + ", ".join("?" * len(DECISION_FIELDS))
                    + ")",
                    [
                        (trial_id, *(_sql(d.get(f)) for f in DECISION_FIELDS))
                        for d in trial.get("decisions", [])
                    ],
                )
            if result.llm_metrics is not None:
                db.execute(
                    "INSERT OR REPLACE INTO llm_metrics (task, cell, policy, metrics) VALUES (?, ?, ?, ?)",
                    (result.task, result.cell, result.policy, json.dumps(result.llm_metrics)),
                )
            db.executemany(
                "INSERT OR IGNORE INTO llm_cache (key, fingerprint, trial_seed, answer) VALUES (?, ?, ?, ?)",
                [(k, fp, seed, json.dumps(answer)) for k, fp, seed, answer in result.new_answers],
            )

    # -- reading ------------------------------------------------------------------------------------
    def trial_rows(self, status: str | None = "ok") -> list[dict[str, Any]]:
        """Tidy rows, one per trial: policy, distribution, robots, arena, resources, seed, deposited, ...
        (``goal_time`` and ``deposits_by_nest`` None in a store older than them)."""
        where = "" if status is None else "WHERE t.status = ?"
        args = () if status is None else (status,)
        rows = self.db.execute(
            "SELECT t.*, c.label, c.robots, c.arena, c.distribution, c.resources FROM trials t "
            f"JOIN cells c ON c.cell = t.cell {where} ORDER BY t.cell, t.policy, t.seed",
            args,
        )
        out = []
        for r in rows:
            row = {**dict.fromkeys(name for name, _ in ADDED_TRIAL_COLUMNS), **dict(r)}
            for key in JSON_TRIAL_FIELDS:
                row[key] = json.loads(row[key]) if row[key] else None
            out.append(row)
        return out

    def tasks(self) -> list[dict[str, Any]]:
        return [dict(r) for r in self.db.execute("SELECT * FROM tasks ORDER BY task")]

    def llm_metrics(self) -> list[dict[str, Any]]:
        rows = self.db.execute("SELECT * FROM llm_metrics ORDER BY cell, policy, task")
        return [{**dict(r), "metrics": json.loads(r["metrics"])} for r in rows]

    def decisions(self) -> list[dict[str, Any]]:
        rows = self.db.execute(
            "SELECT d.*, t.cell, t.policy, t.seed FROM decisions d JOIN trials t ON t.id = d.trial_id "
            "ORDER BY d.id"
        )
        return [dict(r) for r in rows]

    def table(self, name: str) -> list[dict[str, Any]]:
        if name not in ("meta", "cells", "tasks", "trials", "decisions", "llm_metrics", "llm_cache"):
            raise ValueError(f"unknown table {name!r}")
        return [dict(r) for r in self.db.execute(f"SELECT * FROM {name}")]


def _sql(value: Any) -> Any:
    if isinstance(value, dict | list | tuple):
        return json.dumps(value)
    if isinstance(value, bool):
        return int(value)
    return value
