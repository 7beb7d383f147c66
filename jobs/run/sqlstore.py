"""Child-run writes and reads on the local SQLite store, one transaction or a few queries each.

MLflow's SQL store spends ~20 ms of Python per child run on SQLite: ``create_run`` re-reads
the experiment and the new run's inputs, ``log_batch`` opens one session each for params,
metrics and tags, ``set_terminated`` loads the whole run back. For a sweep of short runs that
was most of the orchestration overhead (issue 6). ``SqlWriter`` writes the same rows (a run
and its tags; then its params, metric history, latest metrics, tags and end status) in one
transaction per call, with the standard library's sqlite3 on a connection of its own, in
MLflow's tables (their names from MLflow's models), with MLflow's SQLite pragmas and busy
timeout (set once per connection, where MLflow's session maker sets them again for every
session), its error codes (so ``Tracker._retry`` treats failures alike), its validation and
its stand-ins for NaN and infinities. Through SQLAlchemy's sessions, statements and rows the
two writes of a run took 7.7-9.3 ms of CPU, with sqlite3 4.6-5.9 (Table 1's 306 points,
interleaved): most of what is left is SQLite's own work. A run's metrics come as
series (a key, its values and steps: a curve is one), checked as MLflow checks a metric
once per series, and its history goes in as one prepared statement: Table 1's runs log
about 300 points each, and an entity, a check and a parameter set a point were most of a
run's write (``start_child`` + ``finish_child`` alone, 306 points: 6.1-6.3 ms a run
against 9.2-10.2). For jobs.table1,
``child_runs`` reads a sweep's runs in four queries, and ``curves`` one metric of many runs
in one core query where the client API has one call per run and metric.

tests/test_sqlstore.py checks that each leaves or returns exactly what the client API does;
it fails first if an MLflow upgrade changes what a run is made of. Anything else (a
tracking server, another database) goes through the client API.
"""

from __future__ import annotations

import contextlib
import math
import os
import sqlite3
import uuid
from collections.abc import Iterable, Iterator, Sequence
from types import SimpleNamespace
from typing import Any, NamedTuple

import numpy as np
from mlflow.entities import Metric, Param, Run, RunData, RunInfo, RunTag
from mlflow.exceptions import MlflowException
from mlflow.protos.databricks_pb2 import (
    BAD_REQUEST,
    INTERNAL_ERROR,
    INVALID_PARAMETER_VALUE,
    RESOURCE_DOES_NOT_EXIST,
    TEMPORARILY_UNAVAILABLE,
)
from mlflow.store.tracking.dbmodels import models
from mlflow.store.tracking.sqlalchemy_store import SqlAlchemyStore
from mlflow.utils.mlflow_tags import MLFLOW_PARENT_RUN_ID, MLFLOW_RUN_NAME, MLFLOW_USER
from mlflow.utils.uri import append_to_uri_path
from mlflow.utils.validation import (
    _validate_batch_log_data,
    _validate_metric,
    _validate_param_keys_unique,
)
from sqlalchemy import select

from jobs import vocab

SQLITE = "sqlite"
# what MLflow's session maker runs at the start of every SQLite session (mlflow.store.db.utils):
# each lasts as long as its connection
SQLITE_PRAGMAS = ("PRAGMA foreign_keys = ON;", "PRAGMA busy_timeout = 20000;",
                  "PRAGMA case_sensitive_like = true;")
BUSY_TIMEOUT_S = 20.0  # the same as MLflow's busy_timeout pragma
HISTORY_COLUMNS = ("key", "value", "timestamp", "run_uuid", "step", "is_nan")
FLOAT_MAX = float(np.finfo(np.float64).max)  # MLflow's stand-in for an infinity


def sql_store(client) -> Any | None:
    """The MlflowClient's SQLAlchemy store if it is a SQLite file, else None."""
    try:
        store = client._tracking_client.store
    except AttributeError:  # another MLflow layout: use the client API
        return None
    if not isinstance(store, SqlAlchemyStore) or getattr(store, "db_type", None) != SQLITE:
        return None
    return store


def dispose_engines(path=None) -> None:
    """Close every connection MLflow's SQL stores in this process hold on the SQLite file
    ``path``, or on any database (None). MLflow keeps one engine per database URI for the
    process's life; closing a file's last connection folds its WAL into it. The writers'
    own connections on it (SqlWriter) are closed too."""
    def on_path(database) -> bool:
        return path is None or bool(database) and os.path.abspath(database) == os.path.abspath(path)

    for connection, database in list(_CONNECTIONS.items()):
        if on_path(database):
            _close(connection)
    for engine in list(getattr(SqlAlchemyStore, "_engine_map", {}).values()):
        if on_path(getattr(getattr(engine, "url", None), "database", None)):
            engine.dispose()


# every SqlWriter connection of this process that is open, by the file it is on: kept here
# (not only by its writer) so that the command's exit closes it even when its writer is
# garbage that the exit no longer collects (jobs.cli.exit_fast)
_CONNECTIONS: dict[sqlite3.Connection, str] = {}


def _close(connection: sqlite3.Connection) -> None:
    _CONNECTIONS.pop(connection, None)
    connection.close()


def normal_sync(connection: sqlite3.Connection) -> None:
    """synchronous=NORMAL on ``connection`` if its file is in WAL mode (a commit without an
    fsync: jobs.run.tracking._tune_sqlite, which sets it on MLflow's connections), unless
    QLAMBDA_SQLITE_SYNC=full."""
    if os.environ.get("QLAMBDA_SQLITE_SYNC", "").lower() == "full":
        return
    if str(connection.execute("PRAGMA journal_mode").fetchone()[0]).lower() == "wal":
        connection.execute("PRAGMA synchronous=NORMAL")


class SqlWriter:
    """A local SQLite store's child runs written with the standard library's sqlite3, one
    transaction a call, on a connection of its own (MLflow's engine stays for everything
    else). Through SQLAlchemy's sessions, core statements and rows, a run's two writes were
    about 8 ms of the sweep's process (its commit and the history's insert, SQLite's own
    work, about 3)."""

    def __init__(self, store):
        self.path = store.engine.url.database
        self.artifacts_folder = store.ARTIFACTS_FOLDER_NAME
        self.runs, self.tags = models.SqlRun.__tablename__, models.SqlTag.__tablename__
        self.params, self.metrics = models.SqlParam.__tablename__, models.SqlMetric.__tablename__
        self.latest = models.SqlLatestMetric.__tablename__
        self.experiments = models.SqlExperiment.__tablename__
        names = [models.SqlMetric.__table__.c[column].name
                 for column in HISTORY_COLUMNS]  # KeyError: moved
        self._insert_history = (f"INSERT OR IGNORE INTO {self.metrics} "
                                f"({', '.join(names)}) VALUES ({', '.join('?' * len(names))})")
        self._connection: sqlite3.Connection | None = None

    def _connect(self) -> sqlite3.Connection:
        """The writer's connection, with what MLflow's engine has on every one of its own:
        MLflow's pragmas and, in WAL mode, synchronous=NORMAL (jobs.run.tracking)."""
        if self._connection not in _CONNECTIONS:  # none yet, or closed by dispose_engines
            connection = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None,
                                         check_same_thread=False)
            for pragma in SQLITE_PRAGMAS:
                connection.execute(pragma)
            normal_sync(connection)
            self._connection = connection
            _CONNECTIONS[connection] = self.path
        return self._connection

    def close(self) -> None:
        if self._connection is not None:
            _close(self._connection)
            self._connection = None

    @contextlib.contextmanager
    def _transaction(self, write: bool = True) -> Iterator[sqlite3.Connection]:
        """The connection in one transaction, committed at the end or rolled back, its errors
        mapped to the codes of MLflow's managed session (mlflow.store.db.utils). A write takes
        the write lock first (BEGIN IMMEDIATE: a busy store waits at the start, not halfway);
        a read takes none. A connection whose rollback failed is closed (the next call opens
        another), so that it never stays in a transaction holding the lock."""
        connection = self._connect()
        try:
            if connection.in_transaction:  # left open by an interrupt between two statements
                connection.execute("ROLLBACK")
            connection.execute("BEGIN IMMEDIATE" if write else "BEGIN")
            yield connection
            connection.execute("COMMIT")
        except BaseException as exc:
            self._roll_back(connection)
            if isinstance(exc, MlflowException) or not isinstance(exc, Exception):
                raise
            code = (TEMPORARILY_UNAVAILABLE if isinstance(exc, sqlite3.OperationalError)
                    else BAD_REQUEST if isinstance(exc, sqlite3.Error) else INTERNAL_ERROR)
            raise MlflowException(message=str(exc), error_code=code) from exc

    def _roll_back(self, connection: sqlite3.Connection) -> None:
        try:
            if connection.in_transaction:
                connection.execute("ROLLBACK")
        except sqlite3.Error:
            self.close()

    @classmethod
    def for_client(cls, client) -> SqlWriter | None:
        store = sql_store(client)
        return cls(store) if store is not None else None

    # --- a RUNNING run: what MlflowClient.create_run writes ------------------------------
    def create_run(self, experiment_id: str, tags: dict[str, str], run_name: str) -> str:
        run_id = uuid.uuid4().hex
        rows = {**tags, MLFLOW_RUN_NAME: run_name}
        with self._transaction() as connection:
            location = self._active_experiment(connection, experiment_id)
            connection.execute(
                f"INSERT INTO {self.runs} (run_uuid, name, experiment_id, artifact_uri, "
                "source_type, source_name, entry_point_name, source_version, user_id, status, "
                "start_time, end_time, deleted_time, lifecycle_stage) "
                "VALUES (?, ?, ?, ?, 'UNKNOWN', '', '', '', ?, 'RUNNING', ?, NULL, NULL, 'active')",
                (run_id, run_name, int(experiment_id),
                 append_to_uri_path(location, run_id, self.artifacts_folder),
                 tags.get(MLFLOW_USER, "unknown"), vocab.now_ms()))
            connection.executemany(
                f"INSERT INTO {self.tags} (key, value, run_uuid) VALUES (?, ?, ?)",
                [(k, v, run_id) for k, v in rows.items()])
        return run_id

    def _active_experiment(self, connection, experiment_id: str) -> str:
        """The experiment's artifact location; MLflow's error if it is gone or deleted."""
        row = connection.execute(
            f"SELECT lifecycle_stage, artifact_location FROM {self.experiments} "
            "WHERE experiment_id = ?", (int(experiment_id),)).fetchone()
        if row is None:
            raise MlflowException(f"No Experiment with id={experiment_id} exists",
                                  RESOURCE_DOES_NOT_EXIST)
        if row[0] != "active":
            raise MlflowException(f"The experiment {experiment_id} must be in the 'active' "
                                  f"state. Current state is {row[0]}.", INVALID_PARAMETER_VALUE)
        return row[1]

    # --- the end of a run: log_batch + set_terminated, in one transaction ------------------
    def finish_run(self, run_id: str, series: Sequence, params: Sequence, tags: Sequence,
                   status: str) -> None:
        """Params, metrics (``series``: each a key, its values and steps and one timestamp,
        as tracking.Series; history and latest), tags and ``status`` with the end time. All
        or nothing: a run is never left half-logged, and a retry after a failure redoes it."""
        history, newest = self._metric_rows(run_id, series)
        # each param and tag as log_batch checks it; its count limits (1,000 metrics a
        # request) are for request sizes, which one transaction does not have
        _, params, tags = _validate_batch_log_data([], list(params), list(tags))
        _validate_param_keys_unique(params)
        with self._transaction() as connection:
            self._end(connection, run_id, status)
            self._insert_params(connection, run_id, params)
            if history:  # a point logged before is kept once, as MLflow does
                connection.executemany(self._insert_history, history)
                self._update_latest(connection, run_id, newest)
            self._upsert_tags(connection, run_id, tags)

    @staticmethod
    def _metric_rows(run_id: str, series: Sequence) -> tuple[list[tuple], list[Latest]]:
        """The history rows (in HISTORY_COLUMNS' order) of every series, and each series'
        newest point by (step, timestamp, value) (``_update_latest`` keeps a key's newest). A
        series is checked as MLflow checks a metric (its key, and its first point: the others
        have that point's types), and stored as MLflow stores a value (NaN as 0 with is_nan;
        an infinity as the largest float of its sign)."""
        history: list[tuple] = []
        newest: list[Latest] = []
        for s in series:
            values = np.asarray(s.values, dtype=np.float64)
            steps = np.asarray(s.steps, dtype=np.int64)
            if values.ndim != 1 or values.shape != steps.shape:
                raise MlflowException(f"metric {s.key!r}: {values.size} values for "
                                      f"{steps.size} steps", INVALID_PARAMETER_VALUE)
            if not values.size:
                continue
            _validate_metric(s.key, float(values[0]), s.timestamp, int(steps[0]))
            is_nan = np.isnan(values)
            stored = np.where(is_nan, 0.0, np.clip(values, -FLOAT_MAX, FLOAT_MAX))
            rows = [(s.key, value, s.timestamp, run_id, step, nan)
                    for value, step, nan in zip(stored.tolist(), steps.tolist(),
                                                is_nan.tolist(), strict=True)]
            history += rows
            key, value, timestamp, _, step, nan = max(rows, key=lambda r: (r[4], r[2], r[1]))
            newest.append(Latest(key, value, timestamp, step, nan))
        return history, newest

    def _end(self, connection, run_id: str, status: str) -> None:
        """First, so a missing or deleted run fails the transaction before anything else."""
        row = connection.execute(f"SELECT lifecycle_stage FROM {self.runs} WHERE run_uuid = ?",
                                 (run_id,)).fetchone()
        if row is None:
            raise MlflowException(f"Run with id={run_id} not found", RESOURCE_DOES_NOT_EXIST)
        if row[0] != "active":
            raise MlflowException(f"The run {run_id} must be in the 'active' state. Current "
                                  f"state is {row[0]}.", INVALID_PARAMETER_VALUE)
        connection.execute(f"UPDATE {self.runs} SET status = ?, end_time = ? WHERE run_uuid = ?",
                           (status, vocab.now_ms(), run_id))

    def _insert_params(self, connection, run_id: str, params: Sequence) -> None:
        """New params; one logged before with the same value is fine, another value is not
        (MLflow's rule: params never change)."""
        if not params:
            return
        old = dict(connection.execute(
            f"SELECT key, value FROM {self.params} WHERE run_uuid = ?", (run_id,)).fetchall())
        changed = [p.key for p in params if p.key in old and old[p.key] != p.value]
        if changed:
            raise MlflowException(f"Changing param values is not allowed: {changed} were "
                                  f"already logged for run ID='{run_id}'.",
                                  INVALID_PARAMETER_VALUE)
        new = [(p.key, p.value, run_id) for p in params if p.key not in old]
        if new:
            connection.executemany(
                f"INSERT INTO {self.params} (key, value, run_uuid) VALUES (?, ?, ?)", new)

    def _update_latest(self, connection, run_id: str, rows: Iterable[Latest]) -> None:
        latest: dict[str, Latest] = {}
        for row in rows:
            best = latest.get(row.key)
            if best is None or row.order > best.order:
                latest[row.key] = row
        marks = ", ".join("?" * len(latest))
        old = {r[0]: Latest(*r) for r in connection.execute(
            f"SELECT key, value, timestamp, step, is_nan FROM {self.latest} "
            f"WHERE run_uuid = ? AND key IN ({marks})", (run_id, *latest))}
        fresh = [(*row, run_id) for key, row in latest.items() if key not in old]
        if fresh:
            connection.executemany(
                f"INSERT INTO {self.latest} (key, value, timestamp, step, is_nan, run_uuid) "
                "VALUES (?, ?, ?, ?, ?, ?)", fresh)
        newer = [(row.value, row.timestamp, row.step, row.is_nan, run_id, key)
                 for key, row in latest.items() if key in old and row.order > old[key].order]
        if newer:
            connection.executemany(
                f"UPDATE {self.latest} SET value = ?, timestamp = ?, step = ?, is_nan = ? "
                "WHERE run_uuid = ? AND key = ?", newer)

    def _upsert_tags(self, connection, run_id: str, tags: Sequence) -> None:
        if not tags:
            return
        values = {t.key: t.value for t in tags}  # the last of a repeated key wins, as in MLflow
        connection.executemany(
            f"INSERT INTO {self.tags} (key, value, run_uuid) VALUES (?, ?, ?) "
            "ON CONFLICT (key, run_uuid) DO UPDATE SET value = excluded.value",
            [(k, v, run_id) for k, v in values.items()])
        if MLFLOW_RUN_NAME in values:  # the run's name lives in both places
            connection.execute(f"UPDATE {self.runs} SET name = ? WHERE run_uuid = ?",
                               (values[MLFLOW_RUN_NAME], run_id))

    # --- the look for rival sweeps (Tracker.rivals), every RIVALS_POLL_S of a sweep ---------
    def other_sweeps(self, experiment_id: str, parent_run_id: str, ended_since_ms: int) -> list:
        """The live sweeps' parent runs of the experiment besides ``parent_run_id`` that are
        RUNNING or ended at or after ``ended_since_ms``, each with its info and tags (no
        params or metrics), in one query and a second only for what it found. The client's
        two searches for the same build every run they find whole, this sweep's own parent
        (its whole config) among them: 18 ms a poll, 0.7 CPU-s of Table 1's sweep."""
        with self._transaction(write=False) as connection:
            cursor = connection.cursor()
            cursor.row_factory = _by_name  # this cursor's rows only: _run_info reads names
            infos = cursor.execute(
                f"SELECT * FROM {self.runs} WHERE experiment_id = ? AND "
                "lifecycle_stage = 'active' AND run_uuid != ? AND run_uuid IN "
                f"(SELECT run_uuid FROM {self.tags} WHERE key = ? AND value = ?) AND "
                "(status = ? OR end_time >= ?)",
                (int(experiment_id), parent_run_id, vocab.TAG_ROLE, vocab.ROLE_SWEEP,
                 vocab.RUNNING, ended_since_ms)).fetchall()
            found: dict[str, list] = {r.run_uuid: [] for r in infos}
            if found:
                for run_uuid, key, value in connection.execute(
                        f"SELECT run_uuid, key, value FROM {self.tags} WHERE run_uuid IN "
                        f"({', '.join('?' * len(found))})", list(found)):
                    found[run_uuid].append(RunTag(key, value))
        return [Run(_run_info(r, found[r.run_uuid]), RunData(tags=found[r.run_uuid]))
                for r in infos]


class Latest(NamedTuple):
    """A key's newest point, in the latest-metrics table's column order after its key."""
    key: str
    value: float
    timestamp: int
    step: int
    is_nan: bool

    @property
    def order(self) -> tuple:
        """MLflow's order of metric points: by step, then timestamp, then value."""
        return (self.step, self.timestamp, self.value)


def _by_name(cursor: sqlite3.Cursor, row: tuple) -> SimpleNamespace:
    """A row read by column name, as _run_info reads SQLAlchemy's rows."""
    names = [column[0] for column in cursor.description]
    return SimpleNamespace(**dict(zip(names, row, strict=True)))


def child_runs(store, experiment_id: str, parent_run_id: str, chunk: int = 500) -> list:
    """What ``client.search_runs([experiment_id], "tags.`mlflow.parentRunId` = '<parent>'",
    order_by=["attributes.start_time ASC"])`` returns over all its pages (live runs, each
    with its tags, params and latest metrics), in four queries instead of MLflow's ORM
    loading every tag, param and metric as an object (1.7 s of jobs.table1 over 1,000
    runs)."""
    runs, tags = models.SqlRun.__table__, models.SqlTag.__table__
    params, latest = models.SqlParam.__table__, models.SqlLatestMetric.__table__
    with store.ManagedSessionMaker() as session:
        children = select(tags.c.run_uuid).where(tags.c.key == MLFLOW_PARENT_RUN_ID,
                                                 tags.c.value == parent_run_id)
        infos = session.execute(select(runs).where(
            runs.c.run_uuid.in_(children), runs.c.experiment_id == int(experiment_id),
            runs.c.lifecycle_stage == "active").order_by(
            runs.c.start_time.asc(), runs.c.run_uuid)).all()
        ids = [r.run_uuid for r in infos]
        data = {run_id: ([], [], []) for run_id in ids}
        for i in range(0, len(ids), chunk):
            part = ids[i:i + chunk]
            for r in session.execute(select(latest).where(latest.c.run_uuid.in_(part))):
                data[r.run_uuid][0].append(Metric(r.key, math.nan if r.is_nan else r.value,
                                                  r.timestamp, r.step))
            for r in session.execute(select(params).where(params.c.run_uuid.in_(part))):
                data[r.run_uuid][1].append(Param(r.key, r.value))
            for r in session.execute(select(tags).where(tags.c.run_uuid.in_(part))):
                data[r.run_uuid][2].append(RunTag(r.key, r.value))
    out = []
    for r in infos:
        metrics_, params_, tags_ = data[r.run_uuid]
        info = _run_info(r, tags_)
        out.append(Run(info, RunData(metrics=metrics_, params=params_, tags=tags_)))
    return out


def _run_info(r, tags: Sequence = ()) -> RunInfo:
    """The RunInfo of a row of the runs table (its name from the tag, as MLflow does, where
    the row has none)."""
    name = r.name or next((t.value for t in tags if t.key == MLFLOW_RUN_NAME), None)
    return RunInfo(run_id=r.run_uuid, run_name=name, experiment_id=str(r.experiment_id),
                   user_id=r.user_id, status=r.status, start_time=r.start_time,
                   end_time=r.end_time, lifecycle_stage=r.lifecycle_stage,
                   artifact_uri=r.artifact_uri)


class Point(NamedTuple):
    """One point of a metric's history, as get_metric_history's Metric has it."""
    value: float
    timestamp: int
    step: int


def curves(store, run_ids: Sequence[str], key: str, chunk: int = 500) -> dict[str, list[Point]]:
    """run id -> metric ``key``'s history (points in get_metric_history's order: timestamp,
    step, value; NaN where MLflow flagged it) of every run in ``run_ids`` that logged it:
    one core query per ``chunk`` runs. MLflow's ``get_metric_history_bulk`` builds an ORM
    object and an entity per point: 2.1 s for Table 1's 220 runs, this 0.3 s."""
    metrics = models.SqlMetric.__table__
    c = metrics.c
    out: dict[str, list[Point]] = {}
    with store.ManagedSessionMaker() as session:
        for i in range(0, len(run_ids), chunk):
            query = (select(c.run_uuid, c.value, c.is_nan, c.timestamp, c.step)
                     .where(c.key == key, c.run_uuid.in_(list(run_ids[i:i + chunk])))
                     .order_by(c.run_uuid, c.timestamp, c.step, c.value))
            for run_id, value, is_nan, timestamp, step in session.execute(query):
                out.setdefault(run_id, []).append(
                    Point(math.nan if is_nan else value, timestamp, step))
    return out
