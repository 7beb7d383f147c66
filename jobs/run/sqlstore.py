"""MLflow's tables on the local SQLite store, written and read with the standard library's
sqlite3, without importing MLflow.

Importing MLflow costs 3.1 CPU-s (its package imports its GenAI, data and SQLAlchemy model
modules, and pandas), paid on the sweep's critical path where the actors wait for its
experiment and parent run (issue 17, item 8). So on the default SQLite store every read and
write of a sweep and its report goes through here (through ``jobs.run.liteclient``, in the
client API's shape): the experiment, the runs and their tags, params and metrics, the resume
query, the report's reads. A write is one transaction (MLflow's SQL store takes a session per
kind of row: seven for a child run), with MLflow's SQLite pragmas and busy timeout, its
checks (``check_*``: its rules for names, values and lengths), its error codes (``StoreError``
carries MLflow's code names, which ``Tracker._retry`` reads) and its stand-ins for NaN and
infinities. The table and column names are MLflow's: tests/test_liteclient.py checks them
against MLflow's models, and it and tests/test_sqlstore.py check that every write leaves, and
every read returns, exactly what the client API does, so an MLflow upgrade that changes what a
run is made of fails there first.
The entities (``Run``, ``Experiment``, ``Metric``, ...) have the attributes of MLflow's.
"""

from __future__ import annotations

import contextlib
import math
import os
import posixpath
import re
import sqlite3
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, NamedTuple

import numpy as np

# MLflow's tables and the history's columns (tests/test_sqlstore.py: as MLflow's models name them)
RUNS, TAGS, PARAMS, METRICS, LATEST = "runs", "tags", "params", "metrics", "latest_metrics"
EXPERIMENTS, EXPERIMENT_TAGS = "experiments", "experiment_tags"
HISTORY_COLUMNS = ("key", "value", "timestamp", "run_uuid", "step", "is_nan")
ARTIFACTS_FOLDER = "artifacts"  # a run's artifact URI: <experiment's location>/<run id>/artifacts
DEFAULT_WORKSPACE = "default"  # the experiments table's workspace column (MLflow 3)
# what MLflow's session maker runs at the start of every SQLite session (mlflow.store.db.utils):
# each lasts as long as its connection
SQLITE_PRAGMAS = ("PRAGMA foreign_keys = ON;", "PRAGMA busy_timeout = 20000;",
                  "PRAGMA case_sensitive_like = true;")
BUSY_TIMEOUT_S = 20.0  # the same as MLflow's busy_timeout pragma
FLOAT_MAX = float(np.finfo(np.float64).max)  # MLflow's stand-in for an infinity
# MLflow's tags that say what a run is (mlflow.utils.mlflow_tags)
RUN_NAME_TAG, USER_TAG, PARENT_TAG = "mlflow.runName", "mlflow.user", "mlflow.parentRunId"
RUNNING = "RUNNING"  # a run's status while it runs

# MLflow's error codes (mlflow.protos.databricks_pb2), by name as MlflowException.error_code
INVALID_PARAMETER_VALUE, RESOURCE_DOES_NOT_EXIST = "INVALID_PARAMETER_VALUE", \
    "RESOURCE_DOES_NOT_EXIST"
RESOURCE_ALREADY_EXISTS, BAD_REQUEST = "RESOURCE_ALREADY_EXISTS", "BAD_REQUEST"
TEMPORARILY_UNAVAILABLE, INTERNAL_ERROR = "TEMPORARILY_UNAVAILABLE", "INTERNAL_ERROR"


class StoreError(Exception):
    """What MLflow raises as an MlflowException: a message and its error code's name."""

    def __init__(self, message: str, error_code: str = INTERNAL_ERROR):
        super().__init__(message)
        self.message, self.error_code = message, error_code


def is_store_error(exc: BaseException) -> bool:
    """A store's refusal with its code (a StoreError, or MLflow's MlflowException), not a
    bug: both carry ``error_code``."""
    return getattr(exc, "error_code", None) is not None


# --- entities: MLflow's attribute names, nothing else ---------------------------------------
class Metric(NamedTuple):
    key: str
    value: float
    timestamp: int
    step: int


class Param(NamedTuple):
    key: str
    value: str


class RunTag(NamedTuple):
    key: str
    value: str


@dataclass(frozen=True)
class RunInfo:
    run_id: str
    run_name: str | None
    experiment_id: str
    user_id: str
    status: str
    start_time: int | None
    end_time: int | None
    lifecycle_stage: str
    artifact_uri: str

    @property
    def run_uuid(self) -> str:
        return self.run_id


@dataclass(frozen=True)
class RunData:
    metrics: dict[str, float] = field(default_factory=dict)  # the latest value of each
    params: dict[str, str] = field(default_factory=dict)
    tags: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Run:
    info: RunInfo
    data: RunData


@dataclass(frozen=True)
class Experiment:
    experiment_id: str
    name: str
    artifact_location: str
    lifecycle_stage: str
    tags: dict[str, str]
    creation_time: int | None
    last_update_time: int | None


class Point(NamedTuple):
    """One point of a metric's history, as get_metric_history's Metric has it."""
    value: float
    timestamp: int
    step: int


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


@dataclass(frozen=True)
class RunQuery:
    """What a search of runs asks (jobs.run.liteclient parses MLflow's filter strings into
    one): every tag equal, the status, the run ids, start or end times compared, the order."""
    tags: tuple[tuple[str, str], ...] = ()
    status: str | None = None
    run_ids: tuple[str, ...] | None = None
    times: tuple[tuple[str, str, int], ...] = ()  # (start_time | end_time, comparator, ms)
    ascending: bool = False  # by start time (MLflow's default: newest first)


# --- MLflow's checks (mlflow.utils.validation), by the same rules -------------------------
MAX_KEY_LENGTH, MAX_PARAM_VALUE, MAX_TAG_VALUE = 250, 6000, 8000
MAX_EXPERIMENT_NAME, MAX_EXPERIMENT_TAG_VALUE = 500, 20000
_NAME = re.compile(r"^[/\w.\- :]*$")


def _truncates() -> bool:
    # MLflow's MLFLOW_TRUNCATE_LONG_VALUES (a boolean environment variable, true by default)
    return os.environ.get("MLFLOW_TRUNCATE_LONG_VALUES", "true").lower() in ("true", "1")


def check_name(kind: str, name: Any) -> None:
    """A metric, param or tag key as MLflow takes it: characters, no path tricks, length."""
    if name is None:
        raise StoreError(f"{kind} name cannot be None", INVALID_PARAMETER_VALUE)
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise StoreError(f"Invalid value {name!r} for {kind}: names may only contain "
                         "alphanumerics, underscores (_), dashes (-), periods (.), spaces ( ), "
                         "colon(:) and slashes (/).", INVALID_PARAMETER_VALUE)
    normal = posixpath.normpath(name)
    if normal != name or normal == "." or normal.startswith(("..", "/")):
        raise StoreError(f"Invalid value {name!r} for {kind}: it would resolve to "
                         f"{normal!r} as a file name", INVALID_PARAMETER_VALUE)
    if len(name) > MAX_KEY_LENGTH:
        raise StoreError(f"{kind} {name[:50]!r} exceeds the maximum length of "
                         f"{MAX_KEY_LENGTH}", INVALID_PARAMETER_VALUE)


def _limited(kind: str, value: str | None, limit: int, truncate: bool) -> str | None:
    if value is None or len(value) <= limit:
        return value
    if truncate and _truncates():
        return value[:limit]
    raise StoreError(f"{kind} exceeds the maximum length of {limit}", INVALID_PARAMETER_VALUE)


def check_param(param) -> Param:
    check_name("param key", param.key)
    return Param(param.key, _limited("Param value", param.value, MAX_PARAM_VALUE, True))


def check_tag(tag) -> RunTag:
    check_name("tag key", tag.key)
    return RunTag(tag.key, _limited("Tag value", tag.value, MAX_TAG_VALUE, True))


def check_metric(key: str, value: Any, timestamp: Any, step: Any) -> None:
    check_name("metric name", key)
    if value is None or isinstance(value, bool) or not isinstance(value, (int, float)):
        raise StoreError(f"Invalid value {value!r} for metric {key!r}: it must be a double",
                         INVALID_PARAMETER_VALUE)
    if not isinstance(timestamp, (int, float)) or timestamp < 0:
        raise StoreError(f"metric {key!r}: timestamp {timestamp!r} must be a nonnegative long",
                         INVALID_PARAMETER_VALUE)
    if not isinstance(step, (int, float)):
        raise StoreError(f"metric {key!r}: step {step!r} must be a long",
                         INVALID_PARAMETER_VALUE)


def check_params_unique(params: Sequence) -> None:
    keys = [p.key for p in params]
    dupes = [k for i, k in enumerate(keys) if k in keys[:i]]
    if dupes:
        raise StoreError(f"Duplicate parameter keys have been submitted: {dupes}.",
                         INVALID_PARAMETER_VALUE)


def check_experiment(name: Any, tags: Iterable = ()) -> None:
    if not isinstance(name, str) or not name.strip():
        raise StoreError(f"Invalid experiment name: {name!r}", INVALID_PARAMETER_VALUE)
    if len(name) > MAX_EXPERIMENT_NAME:
        raise StoreError(f"experiment name exceeds the maximum length of {MAX_EXPERIMENT_NAME}",
                         INVALID_PARAMETER_VALUE)
    for tag in tags:
        check_name("experiment tag key", tag.key)
        _limited("experiment tag value", tag.value, MAX_EXPERIMENT_TAG_VALUE, False)


def append_to_uri_path(location: str, *parts: str) -> str:
    """MLflow's append_to_uri_path for a local location (a path or a file: URI without a
    query): the parts joined on with '/'."""
    for part in parts:
        location = posixpath.join(location, part.lstrip("/")) if location else part
    return location


# --- connections --------------------------------------------------------------------------
# every SqlWriter connection of this process that is open, by the file it is on: kept here
# (not only by its writer) so that the command's exit closes it even when its writer is
# garbage that the exit no longer collects (jobs.cli.exit_fast)
_CONNECTIONS: dict[sqlite3.Connection, str] = {}


def dispose_engines(path=None) -> None:
    """Close every connection this process holds on the SQLite file ``path``, or on any
    database (None): the writers' own (SqlWriter), and those of MLflow's SQL stores if MLflow
    is loaded (it keeps one engine per database URI for the process's life). Closing a file's
    last connection folds its WAL into it."""
    def on_path(database) -> bool:
        return path is None or bool(database) and os.path.abspath(database) == os.path.abspath(path)

    for connection, database in list(_CONNECTIONS.items()):
        if on_path(database):
            _close(connection)
    loaded = sys.modules.get("mlflow.store.tracking.sqlalchemy_store")
    store_cls = getattr(loaded, "SqlAlchemyStore", None)
    for engine in list(getattr(store_cls, "_engine_map", {}).values()):
        if on_path(getattr(getattr(engine, "url", None), "database", None)):
            engine.dispose()


def _close(connection: sqlite3.Connection) -> None:
    _CONNECTIONS.pop(connection, None)
    connection.close()


def full_sync() -> bool:
    """QLAMBDA_SQLITE_SYNC=full: no WAL and an fsync per commit (a store on NFS)."""
    return os.environ.get("QLAMBDA_SQLITE_SYNC", "").lower() == "full"


def normal_sync(connection: sqlite3.Connection) -> None:
    """synchronous=NORMAL on ``connection`` if its file is in WAL mode (a commit without an
    fsync: jobs.run.liteclient.tune_sqlite, which sets it on MLflow's connections), unless
    QLAMBDA_SQLITE_SYNC=full."""
    if full_sync():
        return
    if str(connection.execute("PRAGMA journal_mode").fetchone()[0]).lower() == "wal":
        connection.execute("PRAGMA synchronous=NORMAL")


def enable_wal(path: str | os.PathLike) -> None:
    """WAL journal on the store (persistent, in the file): readers such as `mlflow ui` or
    jobs.table1 no longer block the sweep's writes, and commits are cheaper (unless
    QLAMBDA_SQLITE_SYNC=full)."""
    if full_sync():
        return
    con = sqlite3.connect(path, timeout=30)
    try:
        con.execute("PRAGMA journal_mode=WAL")
    finally:
        con.close()


def sql_store(client) -> Any | None:
    """An MlflowClient's SQLAlchemy store if it is a SQLite file, else None."""
    try:
        store = client._tracking_client.store
    except AttributeError:  # not MLflow's client, or another MLflow layout
        return None
    if getattr(store, "db_type", None) != "sqlite" or not hasattr(store, "engine"):
        return None
    return store


class SqlWriter:
    """The SQLite store ``path``'s rows, one transaction a call, on a connection of its own."""

    def __init__(self, path: str | os.PathLike, clock: Callable[[], int] | None = None):
        self.path = os.fspath(path)
        self.clock = clock or _now_ms  # the time in ms that rows get (jobs: vocab.now_ms)
        self._insert_history = (f"INSERT OR IGNORE INTO {METRICS} ({', '.join(HISTORY_COLUMNS)})"
                                f" VALUES ({', '.join('?' * len(HISTORY_COLUMNS))})")
        self._connection: sqlite3.Connection | None = None
        self._lock = threading.RLock()  # one transaction at a time on the shared connection
        self._open = False  # a transaction of this writer is under way

    @classmethod
    def for_client(cls, client, clock: Callable[[], int] | None = None) -> SqlWriter | None:
        """The writer of an MlflowClient's SQLite store (None: another store)."""
        store = sql_store(client)
        return cls(store.engine.url.database, clock) if store is not None else None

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
        another), so that it never stays in a transaction holding the lock. Threads take
        their turns."""
        with self._lock:
            if self._open:  # the same thread again: a nested BEGIN would undo the outer one
                raise RuntimeError("SqlWriter: a transaction inside a transaction")
            connection = self._connect()
            self._open = True
            try:
                if connection.in_transaction:  # left open by an interrupt between statements
                    connection.execute("ROLLBACK")
                connection.execute("BEGIN IMMEDIATE" if write else "BEGIN")
                yield connection
                connection.execute("COMMIT")
            except BaseException as exc:
                self._roll_back(connection)
                if isinstance(exc, StoreError) or not isinstance(exc, Exception):
                    raise
                code = (TEMPORARILY_UNAVAILABLE if isinstance(exc, sqlite3.OperationalError)
                        else BAD_REQUEST if isinstance(exc, sqlite3.Error) else INTERNAL_ERROR)
                raise StoreError(str(exc), code) from exc
            finally:
                self._open = False

    def _roll_back(self, connection: sqlite3.Connection) -> None:
        try:
            if connection.in_transaction:
                connection.execute("ROLLBACK")
        except sqlite3.Error:
            self.close()

    # --- experiments ------------------------------------------------------------------
    def experiment(self, *, name: str | None = None,
                   experiment_id: str | None = None) -> Experiment | None:
        """The experiment of that name or id (None: there is none)."""
        column, value = ("name", name) if name is not None else ("experiment_id",
                                                                  _int_id(experiment_id))
        with self._transaction(write=False) as connection:
            row = connection.execute(
                f"SELECT experiment_id, name, artifact_location, lifecycle_stage, creation_time, "
                f"last_update_time FROM {EXPERIMENTS} WHERE {column} = ?", (value,)).fetchone()
            if row is None:
                return None
            tags = dict(connection.execute(f"SELECT key, value FROM {EXPERIMENT_TAGS} "
                                           "WHERE experiment_id = ?", (row[0],)).fetchall())
        return Experiment(str(row[0]), row[1], row[2], row[3], tags, row[4], row[5])

    def create_experiment(self, name: str, artifact_location: str,
                          tags: Sequence[RunTag] = ()) -> str:
        """What MLflow's create_experiment writes given an absolute artifact location."""
        check_experiment(name, tags)
        now = self.clock()
        with self._transaction() as connection:
            try:
                cursor = connection.execute(
                    f"INSERT INTO {EXPERIMENTS} (name, artifact_location, lifecycle_stage, "
                    "creation_time, last_update_time, workspace) VALUES (?, ?, 'active', ?, ?, ?)",
                    (name, artifact_location, now, now, DEFAULT_WORKSPACE))
            except sqlite3.IntegrityError as exc:
                raise StoreError(f"Experiment(name={name}) already exists. Error: {exc}",
                                 RESOURCE_ALREADY_EXISTS) from exc
            experiment_id = cursor.lastrowid
            connection.executemany(
                f"INSERT INTO {EXPERIMENT_TAGS} (key, value, experiment_id) VALUES (?, ?, ?)",
                [(t.key, t.value, experiment_id) for t in tags])
        return str(experiment_id)

    def add_default_experiment(self, artifact_location: str) -> None:
        """MLflow's Default experiment (id 0), as its store adds it to a store without one."""
        now = self.clock()
        with self._transaction() as connection:
            connection.execute(
                f"INSERT OR IGNORE INTO {EXPERIMENTS} (experiment_id, name, artifact_location, "
                "lifecycle_stage, creation_time, last_update_time, workspace) "
                "VALUES (0, 'Default', ?, 'active', ?, ?, ?)",
                (artifact_location, now, now, DEFAULT_WORKSPACE))

    def set_experiment_tag(self, experiment_id: str, key: str, value: str) -> None:
        check_experiment("-", [RunTag(key, value)])
        with self._transaction() as connection:
            self._active_experiment(connection, experiment_id)
            connection.execute(
                f"INSERT INTO {EXPERIMENT_TAGS} (key, value, experiment_id) VALUES (?, ?, ?) "
                "ON CONFLICT (key, experiment_id) DO UPDATE SET value = excluded.value",
                (key, value, _int_id(experiment_id)))

    def _active_experiment(self, connection, experiment_id: str) -> str:
        """The experiment's artifact location; MLflow's error if it is gone or deleted."""
        row = connection.execute(
            f"SELECT lifecycle_stage, artifact_location FROM {EXPERIMENTS} "
            "WHERE experiment_id = ?", (_int_id(experiment_id),)).fetchone()
        if row is None:
            raise StoreError(f"No Experiment with id={experiment_id} exists",
                             RESOURCE_DOES_NOT_EXIST)
        if row[0] != "active":
            raise StoreError(f"The experiment {experiment_id} must be in the 'active' "
                             f"state. Current state is {row[0]}.", INVALID_PARAMETER_VALUE)
        return row[1]

    # --- a RUNNING run: what MlflowClient.create_run writes ------------------------------
    def create_run(self, experiment_id: str, tags: dict[str, str], run_name: str,
                   start_time: int | None = None) -> str:
        run_id = uuid.uuid4().hex
        rows = {**tags, RUN_NAME_TAG: run_name}
        with self._transaction() as connection:
            location = self._active_experiment(connection, experiment_id)
            connection.execute(
                f"INSERT INTO {RUNS} (run_uuid, name, experiment_id, artifact_uri, "
                "source_type, source_name, entry_point_name, source_version, user_id, status, "
                "start_time, end_time, deleted_time, lifecycle_stage) "
                "VALUES (?, ?, ?, ?, 'UNKNOWN', '', '', '', ?, 'RUNNING', ?, NULL, NULL, 'active')",
                (run_id, run_name, _int_id(experiment_id),
                 append_to_uri_path(location, run_id, ARTIFACTS_FOLDER),
                 tags.get(USER_TAG, "unknown"),
                 self.clock() if start_time is None else start_time))
            connection.executemany(
                f"INSERT INTO {TAGS} (key, value, run_uuid) VALUES (?, ?, ?)",
                [(k, v, run_id) for k, v in rows.items()])
        return run_id

    # --- a run's batch (log_batch), and its end (+ set_terminated), in one transaction -----
    def finish_run(self, run_id: str, series: Sequence, params: Sequence, tags: Sequence,
                   status: str | None) -> None:
        """Params, metrics (``series``: each a key, its values and steps and one timestamp,
        as tracking.Series; history and latest), tags and, unless None, ``status`` with the
        end time. All or nothing: a run is never left half-logged, and a retry after a
        failure redoes it."""
        history, newest = self._metric_rows(run_id, series)
        # each param and tag as log_batch checks it; its count limits (1,000 metrics a
        # request) are for request sizes, which one transaction does not have
        params = [check_param(p) for p in params]
        tags = [check_tag(t) for t in tags]
        check_params_unique(params)
        with self._transaction() as connection:
            self._active_run(connection, run_id)
            if status is not None:
                connection.execute(
                    f"UPDATE {RUNS} SET status = ?, end_time = ? WHERE run_uuid = ?",
                    (status, self.clock(), run_id))
            self._insert_params(connection, run_id, params)
            if history:  # a point logged before is kept once, as MLflow does
                connection.executemany(self._insert_history, history)
                self._update_latest(connection, run_id, newest)
            self._upsert_tags(connection, run_id, tags)

    def set_terminated(self, run_id: str, status: str, end_time: int | None = None) -> None:
        with self._transaction() as connection:
            self._active_run(connection, run_id)
            connection.execute(f"UPDATE {RUNS} SET status = ?, end_time = ? WHERE run_uuid = ?",
                               (status, self.clock() if end_time is None else end_time, run_id))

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
                raise StoreError(f"metric {s.key!r}: {values.size} values for "
                                 f"{steps.size} steps", INVALID_PARAMETER_VALUE)
            if not values.size:
                continue
            check_metric(s.key, float(values[0]), s.timestamp, int(steps[0]))
            is_nan = np.isnan(values)
            stored = np.where(is_nan, 0.0, np.clip(values, -FLOAT_MAX, FLOAT_MAX))
            rows = [(s.key, value, s.timestamp, run_id, step, nan)
                    for value, step, nan in zip(stored.tolist(), steps.tolist(),
                                                is_nan.tolist(), strict=True)]
            history += rows
            key, value, timestamp, _, step, nan = max(rows, key=lambda r: (r[4], r[2], r[1]))
            newest.append(Latest(key, value, timestamp, step, nan))
        return history, newest

    def _active_run(self, connection, run_id: str) -> None:
        """First, so a missing or deleted run fails the transaction before anything else."""
        row = connection.execute(f"SELECT lifecycle_stage FROM {RUNS} WHERE run_uuid = ?",
                                 (run_id,)).fetchone()
        if row is None:
            raise StoreError(f"Run with id={run_id} not found", RESOURCE_DOES_NOT_EXIST)
        if row[0] != "active":
            raise StoreError(f"The run {run_id} must be in the 'active' state. Current "
                             f"state is {row[0]}.", INVALID_PARAMETER_VALUE)

    def _insert_params(self, connection, run_id: str, params: Sequence) -> None:
        """New params; one logged before with the same value is fine, another value is not
        (MLflow's rule: params never change)."""
        if not params:
            return
        old = dict(connection.execute(
            f"SELECT key, value FROM {PARAMS} WHERE run_uuid = ?", (run_id,)).fetchall())
        changed = [p.key for p in params if p.key in old and old[p.key] != p.value]
        if changed:
            raise StoreError(f"Changing param values is not allowed: {changed} were "
                             f"already logged for run ID='{run_id}'.", INVALID_PARAMETER_VALUE)
        new = [(p.key, p.value, run_id) for p in params if p.key not in old]
        if new:
            connection.executemany(
                f"INSERT INTO {PARAMS} (key, value, run_uuid) VALUES (?, ?, ?)", new)

    def _update_latest(self, connection, run_id: str, rows: Iterable[Latest]) -> None:
        latest: dict[str, Latest] = {}
        for row in rows:
            best = latest.get(row.key)
            if best is None or row.order > best.order:
                latest[row.key] = row
        marks = ", ".join("?" * len(latest))
        old = {r[0]: Latest(*r) for r in connection.execute(
            f"SELECT key, value, timestamp, step, is_nan FROM {LATEST} "
            f"WHERE run_uuid = ? AND key IN ({marks})", (run_id, *latest))}
        fresh = [(*row, run_id) for key, row in latest.items() if key not in old]
        if fresh:
            connection.executemany(
                f"INSERT INTO {LATEST} (key, value, timestamp, step, is_nan, run_uuid) "
                "VALUES (?, ?, ?, ?, ?, ?)", fresh)
        newer = [(row.value, row.timestamp, row.step, row.is_nan, run_id, key)
                 for key, row in latest.items() if key in old and row.order > old[key].order]
        if newer:
            connection.executemany(
                f"UPDATE {LATEST} SET value = ?, timestamp = ?, step = ?, is_nan = ? "
                "WHERE run_uuid = ? AND key = ?", newer)

    def _upsert_tags(self, connection, run_id: str, tags: Sequence) -> None:
        if not tags:
            return
        values = {t.key: t.value for t in tags}  # the last of a repeated key wins, as in MLflow
        connection.executemany(
            f"INSERT INTO {TAGS} (key, value, run_uuid) VALUES (?, ?, ?) "
            "ON CONFLICT (key, run_uuid) DO UPDATE SET value = excluded.value",
            [(k, v, run_id) for k, v in values.items()])
        if RUN_NAME_TAG in values:  # the run's name lives in both places
            connection.execute(f"UPDATE {RUNS} SET name = ? WHERE run_uuid = ?",
                               (values[RUN_NAME_TAG], run_id))

    # --- reads ----------------------------------------------------------------------------
    def artifact_uri(self, run_id: str) -> str:
        """The run's artifact URI (MLflow's error if there is no such run)."""
        with self._transaction(write=False) as connection:
            row = connection.execute(f"SELECT artifact_uri FROM {RUNS} WHERE run_uuid = ?",
                                     (run_id,)).fetchone()
        if row is None:
            raise StoreError(f"Run '{run_id}' not found", RESOURCE_DOES_NOT_EXIST)
        return row[0]

    def get_run(self, run_id: str) -> Run:
        """The run, whole (MLflow's error if there is none: a deleted run is still there)."""
        with self._transaction(write=False) as connection:
            cursor = connection.cursor()
            cursor.row_factory = _by_name
            row = cursor.execute(f"SELECT * FROM {RUNS} WHERE run_uuid = ?", (run_id,)).fetchone()
            if row is None:
                raise StoreError(f"Run '{run_id}' not found", RESOURCE_DOES_NOT_EXIST)
            return self._whole(connection, [row])[0]

    def search(self, experiment_ids: Sequence[str], query: RunQuery, max_results: int,
               offset: int = 0) -> tuple[list[Run], bool]:
        """The live runs of the experiments that match ``query``, in MLflow's order (start
        time, then run id), whole; and whether more follow this page."""
        where = [f"experiment_id IN ({', '.join('?' * len(experiment_ids))})",
                 "lifecycle_stage = 'active'"]
        args: list[Any] = [_int_id(e) for e in experiment_ids]
        for key, value in query.tags:
            where.append(f"run_uuid IN (SELECT run_uuid FROM {TAGS} WHERE key = ? AND value = ?)")
            args += [key, value]
        if query.status is not None:
            where.append("status = ?")
            args.append(query.status)
        if query.run_ids is not None:
            where.append(f"run_uuid IN ({', '.join('?' * len(query.run_ids))})")
            args += list(query.run_ids)
        for column, comparator, value in query.times:
            where.append(f"{column} {comparator} ?")
            args.append(value)
        order = "ASC" if query.ascending else "DESC"
        sql = (f"SELECT * FROM {RUNS} WHERE {' AND '.join(where)} ORDER BY "
               f"start_time IS NULL, start_time {order}, run_uuid LIMIT ? OFFSET ?")
        with self._transaction(write=False) as connection:
            cursor = connection.cursor()
            cursor.row_factory = _by_name
            rows = cursor.execute(sql, (*args, max_results + 1, offset)).fetchall()
            more = len(rows) > max_results
            return self._whole(connection, rows[:max_results]), more

    def _whole(self, connection, infos: Sequence, chunk: int = 500) -> list[Run]:
        """The runs of rows of the runs table, each with its latest metrics, params and tags
        (three queries a ``chunk`` of runs)."""
        ids = [r.run_uuid for r in infos]
        data: dict[str, tuple[dict, dict, dict]] = {run_id: ({}, {}, {}) for run_id in ids}
        for i in range(0, len(ids), chunk):
            part = ids[i:i + chunk]
            marks = ", ".join("?" * len(part))
            for run_id, key, value, is_nan in connection.execute(
                    f"SELECT run_uuid, key, value, is_nan FROM {LATEST} "
                    f"WHERE run_uuid IN ({marks})", part):
                data[run_id][0][key] = math.nan if is_nan else value
            for slot, table in ((1, PARAMS), (2, TAGS)):
                for run_id, key, value in connection.execute(
                        f"SELECT run_uuid, key, value FROM {table} WHERE run_uuid IN ({marks})",
                        part):
                    data[run_id][slot][key] = value
        return [Run(_run_info(r, data[r.run_uuid][2]),
                    RunData(metrics=data[r.run_uuid][0], params=data[r.run_uuid][1],
                            tags=data[r.run_uuid][2])) for r in infos]

    def child_runs(self, experiment_id: str, parent_run_id: str) -> list[Run]:
        """What all pages of ``search_runs([experiment_id], "tags.`mlflow.parentRunId` =
        '<parent>'", order_by=["attributes.start_time ASC"])`` hold, in three queries per 500
        runs where MLflow's ORM loads every tag, param and metric as an object (1.7 s of
        jobs.table1 over 1,000 runs)."""
        query = RunQuery(tags=((PARENT_TAG, parent_run_id),), ascending=True)
        return self.search([experiment_id], query, 1 << 62)[0]

    def curves(self, run_ids: Sequence[str], key: str,
               chunk: int = 500) -> dict[str, list[Point]]:
        """run id -> metric ``key``'s history (points in get_metric_history's order:
        timestamp, step, value; NaN where MLflow flagged it) of every run in ``run_ids`` that
        logged it, one query per ``chunk`` runs. MLflow's ``get_metric_history_bulk`` builds
        an ORM object and an entity per point: 2.1 s for Table 1's 220 runs."""
        out: dict[str, list[Point]] = {}
        with self._transaction(write=False) as connection:
            for i in range(0, len(run_ids), chunk):
                part = list(run_ids[i:i + chunk])
                for run_id, value, is_nan, timestamp, step in connection.execute(
                        f"SELECT run_uuid, value, is_nan, timestamp, step FROM {METRICS} "
                        f"WHERE key = ? AND run_uuid IN ({', '.join('?' * len(part))}) "
                        "ORDER BY run_uuid, timestamp, step, value", (key, *part)):
                    out.setdefault(run_id, []).append(
                        Point(math.nan if is_nan else value, timestamp, step))
        return out

    # --- the look for rival sweeps (Tracker.rivals), every RIVALS_POLL_S of a sweep ---------
    def other_sweeps(self, experiment_id: str, parent_run_id: str, ended_since_ms: int,
                     tag: tuple[str, str]) -> list:
        """The live runs of the experiment tagged ``tag`` (a sweep's parent runs) besides
        ``parent_run_id`` that are RUNNING or ended at or after ``ended_since_ms``, each with
        its info and tags (no
        params or metrics), in one query and a second only for what it found. The client's
        two searches for the same build every run they find whole, this sweep's own parent
        (its whole config) among them: 18 ms a poll, 0.7 CPU-s of Table 1's sweep."""
        with self._transaction(write=False) as connection:
            cursor = connection.cursor()
            cursor.row_factory = _by_name  # this cursor's rows only: _run_info reads names
            infos = cursor.execute(
                f"SELECT * FROM {RUNS} WHERE experiment_id = ? AND "
                "lifecycle_stage = 'active' AND run_uuid != ? AND run_uuid IN "
                f"(SELECT run_uuid FROM {TAGS} WHERE key = ? AND value = ?) AND "
                "(status = ? OR end_time >= ?)",
                (_int_id(experiment_id), parent_run_id, *tag, RUNNING,
                 ended_since_ms)).fetchall()
            found: dict[str, dict] = {r.run_uuid: {} for r in infos}
            if found:
                for run_uuid, key, value in connection.execute(
                        f"SELECT run_uuid, key, value FROM {TAGS} WHERE run_uuid IN "
                        f"({', '.join('?' * len(found))})", list(found)):
                    found[run_uuid][key] = value
        return [Run(_run_info(r, found[r.run_uuid]), RunData(tags=found[r.run_uuid]))
                for r in infos]


def _now_ms() -> int:
    return int(time.time() * 1000)


def _int_id(experiment_id: Any) -> int:
    try:
        return int(experiment_id)
    except (TypeError, ValueError):
        raise StoreError(f"No Experiment with id={experiment_id} exists",
                         RESOURCE_DOES_NOT_EXIST) from None


def _by_name(cursor: sqlite3.Cursor, row: tuple) -> SimpleNamespace:
    """A row read by column name."""
    names = [column[0] for column in cursor.description]
    return SimpleNamespace(**dict(zip(names, row, strict=True)))


def _run_info(r, tags: dict[str, str]) -> RunInfo:
    """The RunInfo of a row of the runs table (its name from the tag, as MLflow does, where
    the row has none)."""
    return RunInfo(run_id=r.run_uuid, run_name=r.name or tags.get(RUN_NAME_TAG),
                   experiment_id=str(r.experiment_id), user_id=r.user_id, status=r.status,
                   start_time=r.start_time, end_time=r.end_time,
                   lifecycle_stage=r.lifecycle_stage, artifact_uri=r.artifact_uri)
