"""The part of MLflow's client API a sweep and its report use, on the local SQLite store,
without importing MLflow (``LiteClient``).

The sweep's process used to import MLflow (3.1 CPU-s) before its first run could start, for
a store, an experiment, a parent run and two small artifacts; and its report read and logged
through it. On the default store every one of those is a few rows of MLflow's tables and a
file beside them, which ``jobs.run.sqlstore`` writes and reads. ``LiteClient`` offers them
under the client's own names and signatures, returning entities with the client's
attributes, so ``jobs.run.tracking`` and ``jobs.report.results`` use it as they use
``MlflowClient``. Whatever it does not offer (deleting a run, a search filter outside the
few it parses, an artifact store that is not a local folder) is passed to a real
``MlflowClient``, imported on first use: a default sweep never needs one.

It is used only where it is known to write what MLflow writes (``usable``): a local SQLite
store whose schema is the installed MLflow's (its migration revision is the head of
MLflow's migration scripts: jobs.run.store_template.current), no workspaces, no server
artifact root, and not turned off (``QLAMBDA_STORE_CLIENT=mlflow``).
tests/test_liteclient.py checks every method against MlflowClient's on the same store.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import re
import shutil
import tempfile
import threading
import urllib.parse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from jobs import vocab
from jobs.run import sqlstore, store_template
from jobs.run.sqlstore import (
    INVALID_PARAMETER_VALUE,
    RESOURCE_DOES_NOT_EXIST,
    Metric,
    Param,
    RunQuery,
    RunTag,
    StoreError,
)

OFF = "QLAMBDA_STORE_CLIENT"  # "mlflow": always MLflow's own client
LOGGED_ARTIFACTS_TAG = "mlflow.loggedArtifacts"  # what log_table adds a table to
TEMP_PREFIX = ".artifact.uploading."  # MLflow's local artifact store's staging files
DEFAULT_MAX_RESULTS = 1000  # MlflowClient.search_runs'


@dataclass(frozen=True)
class FileInfo:
    path: str
    is_dir: bool
    file_size: int | None


class PagedList(list):
    """A page of results and the token of the next (None: the last), as MLflow's."""

    def __init__(self, items, token: str | None):
        super().__init__(items)
        self.token = token


# --- when it is used ------------------------------------------------------------------------
def enabled() -> bool:
    """Not turned off, and no MLflow setting that changes what its store writes (workspaces,
    a server's artifact root for the Default experiment)?"""
    if os.environ.get(OFF, "").lower() == "mlflow":
        return False
    return os.environ.get("MLFLOW_ENABLE_WORKSPACES", "").lower() not in ("true", "1") and \
        not os.environ.get("_MLFLOW_SERVER_ARTIFACT_ROOT")


def usable(tracking_uri: str) -> bool:
    """Can ``tracking_uri`` be written and read through ``LiteClient``?"""
    path = vocab.sqlite_path(tracking_uri)
    if path is None or not path.is_file() or not enabled():
        return False
    return store_template.current(path)


def open_fresh_copy(path: Path) -> None:
    """Finish a store just copied from the template as MLflow's store does when it opens one:
    WAL on, and the Default experiment, its artifacts in ./mlruns/0 of the working folder
    (MLflow's default artifact root for a client given no other)."""
    sqlstore.enable_wal(path)
    writer = sqlstore.SqlWriter(path, clock)
    try:
        writer.add_default_experiment(sqlstore.append_to_uri_path(os.path.abspath("mlruns"),
                                                                  "0"))
    finally:
        writer.close()


def clock() -> int:
    """The writers' clock: vocab.now_ms, looked up on each call (tests fix it on vocab)."""
    return vocab.now_ms()


def client_for(tracking_uri: str):
    """A LiteClient where it is ``usable``, else MLflow's own client."""
    if usable(tracking_uri):
        return LiteClient(tracking_uri)
    return mlflow_client(tracking_uri)


def mlflow_client(tracking_uri: str):
    """MLflow's own client, quiet, and on SQLite with the sweep's settings (``tune_sqlite``)."""
    from mlflow.tracking import MlflowClient

    quiet_mlflow()
    if vocab.sqlite_path(tracking_uri) is not None:
        tune_sqlite()
    return MlflowClient(tracking_uri=tracking_uri)


def quiet_mlflow() -> None:
    # alembic and mlflow log INFO lines on store creation; the sweep has its own output
    for name in ("alembic", "mlflow"):
        logging.getLogger(name).setLevel(logging.WARNING)


_SQLITE_TUNED = False


def tune_sqlite() -> None:
    """Commit without an fsync per transaction on SQLite files in WAL mode
    (synchronous=NORMAL: a crash of the process loses nothing; a power cut may lose the last
    commits, which the spool and the resume query redo). QLAMBDA_SQLITE_SYNC=full turns it
    off (jobs.run.sqlstore.normal_sync decides, for MLflow's connections and the writer's).
    Set once per connection (the setting lasts as long as the connection): MLflow opens a
    session per store call, and a check on every checkout cost two statements each."""
    global _SQLITE_TUNED
    if _SQLITE_TUNED:
        return
    from sqlalchemy import event
    from sqlalchemy.engine import Engine

    @event.listens_for(Engine, "connect")
    def _normal_sync(dbapi_conn, _record):  # every SQLite connection of this process
        if type(dbapi_conn).__module__.startswith("sqlite3"):
            sqlstore.normal_sync(dbapi_conn)

    _SQLITE_TUNED = True


def entities(client, metrics=(), params=(), tags=()) -> tuple[list, list, list]:
    """Metrics, params and tags (this module's or MLflow's entities) as ``client`` takes them:
    MLflow's own for MlflowClient (its REST store sends their protos)."""
    if isinstance(client, LiteClient):
        return list(metrics), list(params), list(tags)
    from mlflow.entities import Metric as M
    from mlflow.entities import Param as P
    from mlflow.entities import RunTag as T

    return ([M(m.key, m.value, m.timestamp, m.step) for m in metrics],
            [P(p.key, p.value) for p in params], [T(t.key, t.value) for t in tags])


# --- search filters: the few the sweep and its report ask, as MLflow's SQL store reads them -
_TAG = re.compile(r"tags\.`([^`]+)`\s*=\s*'([^']*)'")
_STATUS = re.compile(r"attributes\.status\s*=\s*'([A-Z]+)'")
_TIME = re.compile(r"attributes\.(start_time|end_time)\s*(>=|<=|>|<|=)\s*(\d+)")
_IDS = re.compile(r"attributes\.run_id\s+IN\s*\(\s*('[^']*'(?:\s*,\s*'[^']*')*)\s*\)")
_ORDER = re.compile(r"attributes\.start_time\s+(ASC|DESC)")


def parse_filter(filter_string: str, order_by=None) -> RunQuery | None:
    """The query of an MLflow filter string and order (None: one this module does not read;
    MLflow's client answers it)."""
    tags, status, ids, times = [], None, None, []
    clauses = [c for c in re.split(r"\s+and\s+", filter_string.strip(), flags=re.IGNORECASE) if c]
    for clause in clauses:
        if m := _TAG.fullmatch(clause):
            tags.append((m[1], m[2]))
        elif (m := _STATUS.fullmatch(clause)) and status is None:
            status = m[1]
        elif (m := _TIME.fullmatch(clause)):
            times.append((m[1], m[2], int(m[3])))
        elif (m := _IDS.fullmatch(clause)) and ids is None:
            ids = tuple(re.findall(r"'([^']*)'", m[1]))
        else:
            return None
    ascending = False
    if order_by:
        if len(order_by) != 1 or not (m := _ORDER.fullmatch(order_by[0].strip())):
            return None
        ascending = m[1] == "ASC"
    return RunQuery(tuple(tags), status, ids, tuple(times), ascending)


class LiteClient:
    """MlflowClient's methods that a sweep and its report call, on a ``usable`` store."""

    def __init__(self, tracking_uri: str):
        self.tracking_uri = tracking_uri
        self.writer = sqlstore.SqlWriter(vocab.sqlite_path(tracking_uri), clock)
        self._mlflow = None

    @property
    def mlflow(self):
        """MLflow's own client on the same store, for what this one does not do."""
        if self._mlflow is None:
            self._mlflow = mlflow_client(self.tracking_uri)
        return self._mlflow

    def close(self) -> None:
        """Close this client's connection (a later call opens another)."""
        self.writer.close()

    def __getattr__(self, name: str):  # delete_run, get_metric_history, ...: MLflow's
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.mlflow, name)

    # --- experiments ------------------------------------------------------------------
    def get_experiment_by_name(self, name: str):
        return self.writer.experiment(name=name)

    def get_experiment(self, experiment_id: str):
        found = self.writer.experiment(experiment_id=experiment_id)
        if found is None:
            raise StoreError(f"No Experiment with id={experiment_id} exists",
                             RESOURCE_DOES_NOT_EXIST)
        return found

    def create_experiment(self, name: str, artifact_location: str | None = None,
                          tags: dict[str, Any] | None = None) -> str:
        if not artifact_location or not _is_absolute_local(artifact_location):
            return self.mlflow.create_experiment(name, artifact_location, tags)  # its default
        return self.writer.create_experiment(
            name, artifact_location, [RunTag(k, str(v)) for k, v in (tags or {}).items()])

    def set_experiment_tag(self, experiment_id: str, key: str, value: Any) -> None:
        self.writer.set_experiment_tag(experiment_id, key, str(value))

    # --- runs -------------------------------------------------------------------------
    def create_run(self, experiment_id: str, start_time: int | None = None,
                   tags: dict[str, Any] | None = None, run_name: str | None = None):
        tags = {k: str(v) for k, v in (tags or {}).items()}
        named = tags.get(sqlstore.RUN_NAME_TAG)
        if not run_name:  # MLflow takes the name from the tag or makes one up
            return self.mlflow.create_run(experiment_id, start_time, tags, run_name)
        if named and named != run_name:
            raise StoreError(f"Both 'run_name' argument and 'mlflow.runName' tag are specified, "
                             f"but with different values (run_name='{run_name}', "
                             f"mlflow.runName='{named}').", INVALID_PARAMETER_VALUE)
        run_id = self.writer.create_run(experiment_id, tags, run_name, start_time or None)
        return self.writer.get_run(run_id)

    def get_run(self, run_id: str):
        return self.writer.get_run(run_id)

    def log_batch(self, run_id: str, metrics=(), params=(), tags=(), synchronous=None) -> None:
        if not (metrics or params or tags):  # MLflow's store returns without a look
            return
        series = [_Single(m.key, m.value, m.step, m.timestamp) for m in metrics]
        self.writer.finish_run(run_id, series, list(params), list(tags), None)

    def set_tag(self, run_id: str, key: str, value: Any, synchronous=None) -> None:
        if key == sqlstore.RUN_NAME_TAG and not str(value):  # MLflow ignores an empty name
            self.writer.artifact_uri(run_id)  # but not a missing run
            return
        self.writer.finish_run(run_id, [], [], [RunTag(key, str(value))], None)

    def set_terminated(self, run_id: str, status: str | None = None,
                       end_time: int | None = None) -> None:
        self.writer.set_terminated(run_id, status or vocab.FINISHED, end_time)

    def search_runs(self, experiment_ids, filter_string: str = "", run_view_type: int = 1,
                    max_results: int = DEFAULT_MAX_RESULTS, order_by=None,
                    page_token: str | None = None):
        query = parse_filter(filter_string, order_by)
        offset = _offset(page_token)
        if query is None or offset is None or run_view_type != 1:  # not ACTIVE_ONLY
            return self.mlflow.search_runs(experiment_ids, filter_string, run_view_type,
                                           max_results, order_by, page_token)
        if isinstance(experiment_ids, str):
            experiment_ids = [experiment_ids]
        runs, more = self.writer.search(list(experiment_ids), query, max_results, offset)
        return PagedList(runs, f"lite:{offset + max_results}" if more else None)

    # --- artifacts: files in the run's artifact folder, as MLflow's local store keeps them --
    def _folder(self, run_id: str) -> Path | None:
        uri = self.writer.artifact_uri(run_id)
        return _local_path(uri) if _is_absolute_local(uri) else None

    def log_artifact(self, run_id: str, local_path: str, artifact_path: str | None = None):
        folder = self._folder(run_id)
        if folder is None:
            return self.mlflow.log_artifact(run_id, local_path, artifact_path)
        _publish(folder, artifact_path, os.path.basename(local_path),
                 lambda f: _copy_from(local_path, f), lambda p: shutil.copystat(local_path, p))

    def log_text(self, run_id: str, text: str, artifact_file: str) -> None:
        self._log_file(run_id, artifact_file, text.encode("utf-8"))

    def log_dict(self, run_id: str, dictionary: Any, artifact_file: str) -> None:
        if os.path.splitext(artifact_file)[1] in (".yml", ".yaml"):
            import yaml

            text = yaml.dump(dictionary, indent=2, default_flow_style=False)
        else:
            text = json.dumps(dictionary, indent=2, default=str)
        self._log_file(run_id, artifact_file, text.encode())

    def _log_file(self, run_id: str, artifact_file: str, content: bytes) -> None:
        folder = self._folder(run_id)
        if folder is None:
            text = content.decode("utf-8")
            return self.mlflow.log_text(run_id, text, artifact_file)
        directory, name = os.path.split(os.path.normpath(artifact_file))
        _publish(folder, directory or None, name, lambda f: f.write(content), _default_mode)

    def log_table(self, run_id: str, data, artifact_file: str) -> None:
        """A table of plain columns (a dict of lists of numbers, strings and None) as JSON in
        the layout of MLflow's log_table (pandas' split orientation), listed in the run's
        logged-artifacts tag; appending to an existing table, a DataFrame, Parquet or
        anything else is MLflow's."""
        folder = self._folder(run_id)
        directory = os.path.dirname(os.path.normpath(artifact_file))
        if folder is None or not isinstance(data, dict) or not artifact_file.endswith(".json") \
                or artifact_file in {
                f.path for f in self.list_artifacts(run_id, directory or None)}:
            return self.mlflow.log_table(run_id, data, artifact_file)
        content = split_json(data).encode("utf-8")
        _publish(folder, directory or None, os.path.basename(artifact_file),
                 lambda f: f.write(content), _default_mode)
        logged = json.loads(self.get_run(run_id).data.tags.get(LOGGED_ARTIFACTS_TAG, "[]"))
        entry = {"path": artifact_file, "type": "table"}
        if entry not in logged:
            self.set_tag(run_id, LOGGED_ARTIFACTS_TAG, json.dumps([*logged, entry]))

    def list_artifacts(self, run_id: str, path: str | None = None) -> list[FileInfo]:
        folder = self._folder(run_id)
        if folder is None:
            return self.mlflow.list_artifacts(run_id, path)
        where = folder / os.path.normpath(path) if path else folder
        _inside(folder, where)
        if not where.is_dir():
            return []
        infos = [FileInfo(os.path.relpath(p, folder).replace(os.sep, "/"), p.is_dir(),
                          None if p.is_dir() else p.stat().st_size)
                 for p in where.iterdir() if not p.name.startswith(TEMP_PREFIX)]
        return sorted(infos, key=lambda f: f.path)

    def download_artifacts(self, run_id: str, path: str, dst_path: str | None = None) -> str:
        folder = self._folder(run_id)
        if folder is None or not path or os.path.isdir(folder / path):
            return self.mlflow.download_artifacts(run_id, path, dst_path)
        source = folder / os.path.normpath(path)
        _inside(folder, source)
        if not source.is_file():
            raise StoreError(f"No such artifact: '{path}'", RESOURCE_DOES_NOT_EXIST)
        target = Path(dst_path or tempfile.mkdtemp()) / source.name  # as MLflow places it
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(source, target)
        return str(target)


class _Single:
    """One metric point as a one-point series (SqlWriter.finish_run's unit)."""

    def __init__(self, key, value, step, timestamp):
        self.key, self.values, self.steps, self.timestamp = key, [value], [step], timestamp
        # checked as given: the series holds floats, in which a None or a string is lost
        sqlstore.check_metric(key, value, timestamp, step)


def split_json(data: dict[str, list]) -> str:
    """Plain columns as the JSON that ``pandas.DataFrame(data).to_json(orient="split",
    index=False)`` writes: the column names and the rows, NaN and infinities as null. Pandas
    rounds floats to 10 digits and writes a column's ints as floats where it also holds None;
    this keeps every value as it is (a reader gets the same table)."""
    columns = list(data)
    lengths = {len(values) for values in data.values()}
    if len(lengths) > 1:
        raise StoreError("the table's columns are not all of one length", INVALID_PARAMETER_VALUE)
    rows = [[_cell(data[c][i]) for c in columns] for i in range(lengths.pop() if lengths else 0)]
    return json.dumps({"columns": columns, "data": rows}, separators=(",", ":"),
                      allow_nan=False)


def _cell(value: Any) -> Any:
    value = value.item() if hasattr(value, "item") else value  # a numpy scalar
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise StoreError(f"a table cell of type {type(value).__name__} is not plain data",
                     INVALID_PARAMETER_VALUE)


# --- local artifact folders -----------------------------------------------------------------
def _is_absolute_local(uri: str) -> bool:
    parsed = urllib.parse.urlparse(uri)
    return parsed.scheme in ("", "file") and not parsed.query and not parsed.netloc and \
        os.path.isabs(urllib.parse.unquote(parsed.path))


def _local_path(uri: str) -> Path:
    return Path(urllib.parse.unquote(urllib.parse.urlparse(uri).path))


def _inside(folder: Path, path: Path) -> None:
    real = os.path.realpath(folder)  # links resolved, as MLflow's check resolves them
    if os.path.commonpath([real, os.path.realpath(path)]) != real:
        raise StoreError(f"Invalid path: {path} is outside the run's artifacts",
                         INVALID_PARAMETER_VALUE)


def _publish(folder: Path, artifact_path: str | None, name: str, write, finish) -> None:
    """A file ``name`` in the run's ``folder``/``artifact_path``, written whole to a staging
    file beside it and then renamed into place, as MLflow's local artifact store does."""
    directory = folder / os.path.normpath(artifact_path) if artifact_path else folder
    _inside(folder, directory / name)
    if not name or name in (".", "..") or "/" in name or name.startswith(TEMP_PREFIX):
        raise StoreError(f"Invalid artifact file name {name!r}", INVALID_PARAMETER_VALUE)
    directory.mkdir(parents=True, exist_ok=True)
    handle, staging = tempfile.mkstemp(dir=directory, prefix=TEMP_PREFIX)
    try:
        with os.fdopen(handle, "wb") as f:
            write(f)
        finish(staging)
        os.replace(staging, directory / name)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(staging)
        raise


def _copy_from(local_path: str, f) -> None:
    with open(local_path, "rb") as source:
        shutil.copyfileobj(source, f)


_UMASK_LOCK = threading.Lock()  # reading the umask sets it for a moment


def _default_mode(path: str) -> None:
    """The mode ``open()`` gives a new file (mkstemp's is 0600), as MLflow sets it."""
    with _UMASK_LOCK:
        umask = os.umask(0)
        os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def _offset(page_token: str | None) -> int | None:
    """The offset of one of this client's page tokens (None: another's)."""
    if not page_token:
        return 0
    if isinstance(page_token, str) and page_token.startswith("lite:") and \
            page_token[5:].isdigit():
        return int(page_token[5:])
    return None


__all__ = ["LiteClient", "Metric", "Param", "RunTag", "client_for", "entities", "usable"]
