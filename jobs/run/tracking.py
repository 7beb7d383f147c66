"""The run wing's one door to MLflow: store and experiment, parent and child runs, batched
metrics, the resume query, and reading runs back. On the default SQLite store it goes through
``jobs.run.liteclient`` (MLflow's client API without MLflow: its import, 3.1 CPU-s, was on the
sweep's critical path), and a child run's two writes through ``jobs.run.sqlstore`` directly (a
transaction each, where MLflow's client takes seven sessions over three calls). Anywhere else
(a tracking server, another database) it is MLflow's client.

Only the driver writes (actors return plain dicts), so the default SQLite store has one
writer and a cluster's workers need no route to the tracking server. Reading the store
before a sweep starts never creates it: a sweep rejected for bad input leaves no trace.
Every write is retried with backoff (a busy SQLite file, a tracking server restarting)
for up to ``tracking.retry_timeout_s`` before it is an error.
"""

from __future__ import annotations

import getpass
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import numpy as np

# MLflow is imported only where a store needs MLflow's own client (jobs.run.liteclient.usable):
# a tracking server, another database, or the first store of an MLflow version (its migrations)
from jobs import vocab
from jobs.errors import UserError
from jobs.run import liteclient, store_template
from jobs.run.grid import RunSpec, TrackingOptions
from jobs.run.spool import GONE, driver_id, driver_state
from jobs.run.sqlstore import Metric, Param, RunTag, SqlWriter, enable_wal

T = TypeVar("T")
BATCH = 1000  # MLflow's limit of metrics per log_batch call
# MLflow 3's UI opens an untagged experiment in its GenAI view ("Send your first trace"),
# its runs behind a toggle; this kind opens it on the runs table.


class TrackingError(RuntimeError):
    """A write that kept failing for retry_timeout_s."""


def _http_defaults(timeout_s: float) -> None:
    # MLflow's own HTTP retries go up to minutes; keep them short and retry ourselves, so a
    # dead server is reported within tracking.timeout_s and an outage within retry_timeout_s
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "2")
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR", "1")
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", str(max(int(timeout_s), 30)))


def _create_sqlite_store(path: Path) -> None:
    """Create a fresh SQLite store so that it appears complete or not at all: MLflow makes
    its tables in a file beside it (WAL on from the start), which is then linked into place.
    A reader polling the path (jobs.table1, a test waiting for the first runs) that opened a
    half-made store would start the same migrations, and two processes migrating one file
    leave it unusable for good ("table ... already exists"). Two sweeps creating it at once:
    the first link wins and the other's file is discarded. The tables come from a template
    when there is one (jobs.run.store_template: MLflow's migrations run once per version),
    finished without MLflow (jobs.run.liteclient.open_fresh_copy)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fresh = path.with_name(f"{path.name}.{os.getpid()}.new")
    store_template.remove_sqlite(fresh)  # left by a creation that died
    try:
        store_template.make_store(fresh, _open_new_store, _open_copy)
        try:
            os.link(fresh, path)  # never replaces: a store already there is kept
        except FileExistsError:
            pass
    finally:
        store_template.remove_sqlite(fresh)


def _open_copy(path: Path) -> None:
    """A template's copy finished as MLflow would (WAL, the Default experiment), without it
    where the lite client will be used on it, else by MLflow (``_open_new_store``)."""
    if liteclient.enabled():
        liteclient.open_fresh_copy(path)
    else:
        _open_new_store(path)


def _open_new_store(path: Path) -> None:
    """Open a new store once and close it: on an empty path MLflow migrates its tables, on a
    template's copy it checks them and adds the Default experiment."""
    from mlflow.tracking import MlflowClient

    from jobs.run.sqlstore import dispose_engines, sql_store

    liteclient.quiet_mlflow()
    enable_wal(path)
    try:
        sql_store(MlflowClient(tracking_uri=vocab.sqlite_uri(path)))  # migrated, or checked
    finally:  # opened or refused: closing the last connection folds the WAL into the file,
        dispose_engines(path)  # and a later store on this path must not reuse a stale one


def resolve_uri(opts: TrackingOptions, cwd: str | os.PathLike | None = None) -> tuple[str, Path]:
    """(tracking URI, absolute store dir); the default is a SQLite file in the store dir."""
    store = (Path(cwd or os.getcwd()) / opts.store_dir).resolve()
    return (opts.uri or vocab.local_store_uri(store)), store


class Tracker:
    def __init__(self, opts: TrackingOptions, cwd: str | os.PathLike | None = None):
        self.opts = opts
        self.uri, self.store_dir = resolve_uri(opts, cwd)
        self.experiment_name = opts.experiment
        self.experiment_id: str | None = None
        self.write_seconds = 0.0  # time spent in MLflow writes (reported on the parent run)
        self.retry_timeout_s = opts.retry_timeout_s  # lowered on the way out of a failed sweep
        self._client = None
        self._sql: SqlWriter | None = None  # the child runs' writer on a local SQLite store
        self.parent_started_ms = 0  # start time of this sweep's parent run
        self.planned_ms = 0  # when the resume query ran
        _http_defaults(opts.timeout_s)

    # --- connection ------------------------------------------------------------------
    @property
    def client(self):
        """A LiteClient on a store it can serve (jobs.run.liteclient.usable), else MLflow's."""
        if self._client is None:
            if liteclient.usable(self.uri):
                self._client = liteclient.LiteClient(self.uri)
                self._sql = self._client.writer
                return self._client
            self._client = liteclient.mlflow_client(self.uri)
            if self.is_local_sqlite:
                self._sql = SqlWriter.for_client(self._client, liteclient.clock)
        return self._client

    @property
    def sql(self):
        """The one-transaction writer of child runs, or None (a tracking server)."""
        return self._sql if self.client is not None else None

    @property
    def is_local_sqlite(self) -> bool:
        return vocab.sqlite_path(self.uri) is not None

    @property
    def artifact_location(self) -> str | None:
        # a local store keeps artifacts beside its database; a server uses its own root
        return (self.store_dir / "artifacts").as_uri() if self.opts.uri is None else None

    def store_exists(self) -> bool:
        path = vocab.sqlite_path(self.uri)
        return path is None or path.exists()

    def probe(self) -> None:
        """Fail fast (UserError) if the store cannot be used; writes nothing."""
        if vocab.is_http(self.uri):
            self._probe_http()
        path = vocab.sqlite_path(self.uri)
        if path is not None and not path.exists():
            self._probe_creatable(path.parent)
            return
        try:
            self._experiment(create=False)
        except UserError:
            raise
        except Exception as exc:  # noqa: BLE001 - any failure to read is "cannot be used"
            raise UserError(f"tracking store {self.uri} cannot be read: "
                            f"{type(exc).__name__}: {exc}") from exc

    def _probe_http(self) -> None:
        try:
            status = vocab.probe_health(self.uri, self.opts.timeout_s)
        except OSError as exc:
            reason = getattr(exc, "reason", exc)
            raise UserError(f"tracking.uri={self.uri}: cannot reach the tracking server "
                            f"({reason})") from exc
        if status != 200:
            raise UserError(f"tracking.uri={self.uri}: {vocab.health_url(self.uri)} answered "
                            f"HTTP {status} "
                            "(is this an MLflow tracking server?)")

    def _probe_creatable(self, directory: Path) -> None:
        existing = directory
        while not existing.exists():
            existing = existing.parent
        if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
            raise UserError(f"tracking store {directory} cannot be created "
                            f"({existing} is not a writable directory)")

    # --- experiment --------------------------------------------------------------------
    def _experiment(self, create: bool) -> str | None:
        exp = self.client.get_experiment_by_name(self.experiment_name)
        if exp is not None and exp.lifecycle_stage == "deleted":
            raise UserError(f"experiment {self.experiment_name!r} is deleted in {self.uri}; "
                            "restore it (mlflow experiments restore) or set tracking.experiment")
        if exp is not None:
            self.experiment_id = exp.experiment_id
            if create:
                for key, value in self._ui_tags().items():
                    if key not in exp.tags or key == vocab.TAG_EXPERIMENT_KIND \
                            and exp.tags[key] != value:
                        self._write("tag experiment", self.client.set_experiment_tag,
                                    self.experiment_id, key, value)
        elif create:
            self.experiment_id = self._write(
                "create experiment", self.client.create_experiment, self.experiment_name,
                artifact_location=self.artifact_location, tags=self._ui_tags())
        return self.experiment_id

    @staticmethod
    def _ui_tags() -> dict[str, str]:
        """What MLflow's UI reads from an experiment: its kind, the grid's runs view (a view
        a user changed is kept: only a missing one is written)."""
        return {vocab.TAG_EXPERIMENT_KIND: vocab.EXPERIMENT_KIND,
                vocab.TAG_RUNS_VIEW: vocab.runs_view_tag(vocab.now_ms())}

    def ensure_experiment(self) -> str:
        """Create store and experiment (only the driver does: several processes creating a
        fresh SQLite store at once race in its migrations; actors never touch MLflow)."""
        path = vocab.sqlite_path(self.uri)
        if path is not None:
            self.store_dir.mkdir(parents=True, exist_ok=True)
            if not path.exists():
                self._retry("create the store", lambda: _create_sqlite_store(path))
            else:  # made elsewhere (mlflow ui, an older sweep): WAL from now on
                self._retry("enable WAL", lambda: enable_wal(path))
        return self._retry("open experiment", lambda: self._experiment(create=True))

    # --- writes ------------------------------------------------------------------------
    def _retry(self, what: str, fn: Callable[[], T]) -> T:
        deadline = time.monotonic() + self.retry_timeout_s
        delay = 0.25
        while True:
            try:
                return fn()
            except UserError:
                raise
            except Exception as exc:  # noqa: BLE001 - which errors are transient is unknowable
                if not _transient(exc) or time.monotonic() + delay > deadline:
                    raise TrackingError(f"{what} failed ({self.uri}): "
                                        f"{type(exc).__name__}: {exc}") from exc
                time.sleep(delay)
                delay = min(delay * 2, 5.0)

    def _write(self, what: str, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
        started = time.perf_counter()
        try:
            return self._retry(what, lambda: fn(*args, **kwargs))
        finally:
            self.write_seconds += time.perf_counter() - started

    def _batch(self, run_id: str, metrics=(), params=(), tags=()) -> None:
        metrics, params, tags = liteclient.entities(self.client, metrics, params, tags)
        for i in range(0, max(len(metrics), 1), BATCH):
            self._write("log_batch", self.client.log_batch, run_id, metrics=metrics[i:i + BATCH],
                        params=list(params) if i == 0 else [],
                        tags=list(tags) if i == 0 else [], synchronous=True)

    def _terminate(self, run_id: str, status: str) -> None:
        self._write("set_terminated", self.client.set_terminated, run_id, status)

    def _end_child(self, run_id: str, status: str, series=(), params=(), tags=()) -> None:
        """A child run's last write: its params, metrics (Series) and tags, then its end
        status (on SQLite all in one transaction)."""
        if self.sql is None:
            metrics = [m for s in series for m in s.metrics()]
            self._batch(run_id, metrics=metrics, params=params, tags=tags)
            self._terminate(run_id, status)
            return
        self._write(f"end child run {status}", self.sql.finish_run, run_id, series, params,
                    tags, status)

    # --- the parent run (one per sweep invocation) ----------------------------------------
    def start_parent(self, *, name: str, tags: dict[str, str], params: dict[str, Any],
                     artifacts: dict[str, Any]) -> str:
        tags = {**_source_tags(), **tags, vocab.TAG_DRIVER: driver_id(),
                vocab.TAG_HEARTBEAT: f"{time.time():.0f}", vocab.TAG_ROLE: vocab.ROLE_SWEEP}
        run = self._write("create parent run", self.client.create_run, self.experiment_id,
                          tags=tags, run_name=name)
        run_id = run.info.run_id
        self.parent_started_ms = run.info.start_time or 0
        try:
            self._batch(run_id, params=_params(params))
            for path, content in artifacts.items():
                self.log_artifact(run_id, path, content)
        except BaseException:
            # no half-written parent: a start that failed here leaves no trace in the store
            try:
                self.client.delete_run(run_id)
            except Exception:  # noqa: BLE001 - the store may be what failed
                pass
            raise
        return run_id

    def heartbeat(self, run_id: str) -> None:
        """Renew this driver's lease on the points it holds (see ``holder``)."""
        self._write("heartbeat", self.client.set_tag, run_id, vocab.TAG_HEARTBEAT,
                    f"{time.time():.0f}")

    def log_artifact(self, run_id: str, path: str, content: Any) -> None:
        if isinstance(content, str):
            self._write(f"log {path}", self.client.log_text, run_id, content, path)
        else:
            self._write(f"log {path}", self.client.log_dict, run_id, content, path)

    def end_parent(self, run_id: str, status: str, metrics: dict[str, float],
                   tags: dict[str, str] | None = None) -> None:
        now = vocab.now_ms()
        self._batch(run_id, metrics=[_metric(k, v, now, 0) for k, v in metrics.items()],
                    tags=_tags(tags or {}))
        self._terminate(run_id, status)

    # --- child runs (one per grid point) ---------------------------------------------------
    def start_child(self, spec: RunSpec, parent_id: str, tags: dict[str, str]) -> str:
        """A RUNNING child run (params come with its result: one call less per run)."""
        tags = {**_source_tags(), **tags, vocab.TAG_PARENT: parent_id,
                vocab.TAG_ROLE: vocab.ROLE_POINT, vocab.TAG_RUN_KEY: spec.key,
                vocab.TAG_SYSTEM: spec.system}
        if self.sql is not None:
            return self._write("create child run", self.sql.create_run, self.experiment_id,
                               tags, spec.label())
        run = self._write("create child run", self.client.create_run, self.experiment_id,
                          tags=tags, run_name=spec.label())
        return run.info.run_id

    # --- the lease: one driver per grid point --------------------------------------------
    def holder(self, spec: RunSpec, run_id: str, parent_id: str, since_ms: int = 0):
        """Our child run ``run_id`` leases ``spec``'s point: the other run that holds it
        instead, or None if the point is ours. Two drivers running the same grid both create
        their lease, then both look: the point belongs to a FINISHED run if there is one,
        else to the oldest live lease (start time, then run id), so both reach the same
        verdict without any lock. A lease is live while its sweep is RUNNING and its driver
        shows signs of life (its process on this host, its heartbeat elsewhere). FINISHED runs
        started before ``since_ms`` do not count (rerun=true redoes them on purpose)."""
        runs = self._retry("look up leases", lambda: self.client.search_runs(
            [self.experiment_id], f"tags.`{vocab.TAG_RUN_KEY}` = '{spec.key}'",
            max_results=100))
        mine = next((r for r in runs if r.info.run_id == run_id), None)
        ours = (mine.info.start_time or 0, run_id) if mine else (float("inf"), run_id)
        rivals = [r for r in runs if r.info.run_id != run_id
                  and r.data.tags.get(vocab.TAG_PARENT) != parent_id
                  and r.data.tags.get(vocab.TAG_ROLE) == vocab.ROLE_POINT]
        done = [r for r in rivals if r.info.status == vocab.FINISHED
                and (r.info.start_time or 0) >= since_ms]
        if done:
            return min(done, key=lambda r: r.info.start_time or 0)
        older = sorted((r for r in rivals if r.info.status == vocab.RUNNING
                        and ((r.info.start_time or 0), r.info.run_id) < ours),
                       key=lambda r: ((r.info.start_time or 0), r.info.run_id))
        return next((r for r in older if self.lease_live(r)), None)

    def rivals(self, parent_id: str) -> bool:
        """Is another sweep at work on this experiment (RUNNING with a live driver), or did
        one end since this sweep planned? Only then are leases checked (``holder``): one
        query per poll instead of one per run."""
        if self.sql is not None:
            others = self._retry("look up sweeps", lambda: self.sql.other_sweeps(
                self.experiment_id, parent_id, self.planned_ms,
                (vocab.TAG_ROLE, vocab.ROLE_SWEEP)))
            return any((r.info.end_time or -1) >= self.planned_ms or self.sweep_live(r)
                       for r in others)
        sweep = f"tags.`{vocab.TAG_ROLE}` = '{vocab.ROLE_SWEEP}'"
        running = self._retry("look up sweeps", lambda: self.client.search_runs(
            [self.experiment_id], f"{sweep} and attributes.status = '{vocab.RUNNING}'",
            max_results=100))
        if any(r.info.run_id != parent_id and self.sweep_live(r) for r in running):
            return True
        ended = self._retry("look up sweeps", lambda: self.client.search_runs(
            [self.experiment_id], f"{sweep} and attributes.end_time >= {self.planned_ms}",
            max_results=1))
        return bool(ended)

    def lease_live(self, run, parents: dict[str, bool] | None = None) -> bool:
        """Is the RUNNING child run ``run`` held by a driver that is still at work?
        ``parents``: the answers of one poll by parent run id, asked once each (filled in)."""
        if run.info.status != vocab.RUNNING:
            return False
        parent_id = run.data.tags.get(vocab.TAG_PARENT, "")
        if parents is not None and parent_id in parents:
            return parents[parent_id]
        try:
            parent = self.client.get_run(parent_id)
        except Exception:  # noqa: BLE001 - no parent run: nobody will finish it
            live = False
        else:
            live = self.sweep_live(parent)
        if parents is not None:
            parents[parent_id] = live
        return live

    def sweep_live(self, parent) -> bool:
        """Is the sweep of parent run ``parent`` RUNNING, its driver showing signs of life?"""
        if parent.info.status != vocab.RUNNING:
            return False
        if driver_state(parent.data.tags.get(vocab.TAG_DRIVER, "")) == GONE:
            return False
        beat = parent.data.tags.get(vocab.TAG_HEARTBEAT) or (parent.info.start_time or 0) / 1000
        try:
            return time.time() - float(beat) < vocab.LEASE_S
        except ValueError:
            return False

    def run_status(self, run_id: str):
        """The run (None if it is gone)."""
        try:
            return self.client.get_run(run_id)
        except Exception:  # noqa: BLE001 - deleted, or a transient error: ask again later
            return None

    def withdraw(self, run_id: str) -> None:
        """Give up a lease another driver holds: the run is deleted (never counted)."""
        self._write("withdraw lease", self.client.delete_run, run_id)

    def close_orphans(self, parent_id: str) -> int:
        """Child runs of this sweep still RUNNING at its end (a create that a flaky server
        applied although the call failed, and we retried): KILLED, so none claims to run."""
        orphans = self.search(f"tags.`{vocab.TAG_PARENT}` = '{parent_id}' "
                              f"and attributes.status = '{vocab.RUNNING}'")
        for run in orphans:
            self._terminate(run.info.run_id, vocab.KILLED)
        return len(orphans)

    def finish_child(self, run_id: str, spec: RunSpec, payload: dict[str, Any],
                     attempts: int) -> None:
        """Log a run's result in one batch (params, scalars, curves) and mark it FINISHED."""
        result = payload["result"]
        now = vocab.now_ms()
        series = [Series.scalar(name, result[field], now)
                  for name, field in vocab.RESULT_METRICS.items()]
        series.append(Series.scalar(vocab.M_OPTIMUM, payload["optimum"], now))
        series += curve_series(result, self.opts.curve_every, spec.monitor_every, now)
        worker = payload.get("worker") or {}
        tags = {vocab.TAG_WORKER: f"{worker.get('host')}:{worker.get('pid')}",
                vocab.TAG_ATTEMPTS: str(attempts)}
        self._end_child(run_id, vocab.FINISHED, series=series,
                        params=_params(point_params(spec, payload)), tags=_tags(tags))

    def fail_child(self, run_id: str, spec: RunSpec, error: str, details: str,
                   attempts: int) -> None:
        tags = {vocab.TAG_ERROR: error[:5000], vocab.TAG_ATTEMPTS: str(attempts)}
        if details:  # before the end: a run that ended carries everything it will carry
            self.log_artifact(run_id, vocab.A_ERROR, details)
        self._end_child(run_id, vocab.FAILED, params=_params(point_params(spec)), tags=_tags(tags))

    def kill_child(self, run_id: str, spec: RunSpec) -> None:
        self._end_child(run_id, vocab.KILLED, params=_params(point_params(spec)))

    # --- reading back ----------------------------------------------------------------------
    def search(self, filter_string: str = "", max_results: int = 5000) -> list:
        """Every run of the experiment matching ``filter_string`` (all pages)."""
        if self.experiment_id is None and (not self.store_exists() or
                                           self._experiment(create=False) is None):
            return []
        runs, token = [], None
        while True:
            page = self.client.search_runs([self.experiment_id], filter_string=filter_string,
                                           max_results=max_results, page_token=token)
            runs.extend(page)
            token = page.token
            if not token:
                return runs

    def finished_runs(self) -> dict[str, str]:
        """run key -> run id of every FINISHED child run (the resume query)."""
        self.planned_ms = vocab.now_ms()  # sweeps that end after this may have done our points
        found: dict[str, str] = {}
        flt = (f"tags.`{vocab.TAG_ROLE}` = '{vocab.ROLE_POINT}' "
               f"and attributes.status = '{vocab.FINISHED}'")
        for run in sorted(self.search(flt), key=lambda r: r.info.start_time or 0):
            key = run.data.tags.get(vocab.TAG_RUN_KEY)
            if key:
                found.setdefault(key, run.info.run_id)
        return found

    def mark_stale(self) -> int:
        """Sweeps left RUNNING by a driver that died on this host: mark them and their RUNNING
        children KILLED, so the store says what happened (their points are redone anyway,
        since only FINISHED runs are skipped). Returns the number of runs marked."""
        marked = 0
        for parent in self.search(f"tags.`{vocab.TAG_ROLE}` = '{vocab.ROLE_SWEEP}' "
                                  f"and attributes.status = '{vocab.RUNNING}'"):
            if driver_state(parent.data.tags.get(vocab.TAG_DRIVER, "")) != GONE:
                continue  # alive, or another host's: not ours to judge
            for child in self.search(f"tags.`{vocab.TAG_PARENT}` = '{parent.info.run_id}' "
                                     f"and attributes.status = '{vocab.RUNNING}'"):
                self._terminate(child.info.run_id, vocab.KILLED)
                marked += 1
            self._batch(parent.info.run_id, tags=_tags(
                {vocab.TAG_ERROR: "driver died (marked KILLED by a later sweep)"}))
            self._terminate(parent.info.run_id, vocab.KILLED)
            marked += 1
        return marked


# --- conversions ---------------------------------------------------------------------------
def point_params(spec: RunSpec, payload: dict[str, Any] | None = None) -> dict[str, Any]:
    """The child run's params: every field of its RunSpec (POINT_PARAMS and the rest)."""
    params = {k: v for k, v in spec.to_dict().items()}
    if payload is not None:
        params["shortest_path"] = payload["shortest_path"]
    return params


def curve_indices(n_blocks: int, curve_every: int | None, monitor_every: int) -> np.ndarray:
    """Which monitoring blocks to log: every k-th (k = curve_every / monitor_every), and
    always the last one, so the UI's curve ends where the run ended."""
    k = max(1, (curve_every or monitor_every) // monitor_every)
    idx = np.arange(k - 1, n_blocks, k)
    if n_blocks and (idx.size == 0 or idx[-1] != n_blocks - 1):
        idx = np.append(idx, n_blocks - 1)
    return idx


class Series(NamedTuple):
    """One metric's points of a run, logged at one time: a curve, or a scalar at step 0."""

    key: str
    values: np.ndarray  # float64
    steps: np.ndarray  # int64, one per value
    timestamp: int  # ms

    @classmethod
    def scalar(cls, key: str, value: Any, timestamp: int) -> Series:
        return cls(key, np.array([float(value)]), np.zeros(1, dtype=np.int64),
                   timestamp)

    def metrics(self) -> list[Metric]:
        """The points as Metric entities (for the client API: Tracker._batch)."""
        return [_metric(self.key, value, self.timestamp, step)
                for value, step in zip(self.values.tolist(), self.steps.tolist(), strict=True)]


def curve_series(result: dict[str, Any], curve_every: int | None, monitor_every: int,
                 timestamp: int) -> list[Series]:
    """A run's curves (reward a block, cumulative reward, CPU seconds) at the logged blocks."""
    reward = np.asarray(result["curve"], dtype=np.float64)
    cpu = np.cumsum(np.asarray(result["cpu_curve"], dtype=np.float64))
    cumulative = np.cumsum(reward)
    steps = np.asarray(result["block_ends"], dtype=np.int64)
    idx = curve_indices(len(reward), curve_every, monitor_every)
    return [Series(name, values[idx], steps[idx], timestamp)
            for name, values in ((vocab.C_REWARD, reward), (vocab.C_CUMULATIVE, cumulative),
                                 (vocab.C_CPU, cpu))]


def _metric(key: str, value: Any, timestamp: int, step: int) -> Metric:
    return Metric(key, float(value), timestamp, step)


def _params(params: dict[str, Any]) -> list[Param]:
    return [Param(k, _text(v)) for k, v in params.items()]


def _tags(tags: dict[str, Any]) -> list[RunTag]:
    return [RunTag(k, _text(v)) for k, v in tags.items()]


def _text(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(map(str, value)) + "]"
    return "null" if value is None else str(value)


def _source_tags() -> dict[str, str]:
    try:
        user = getpass.getuser()
    except Exception:  # noqa: BLE001 - no passwd entry in some containers
        user = "unknown"
    return {"mlflow.user": user, "mlflow.source.name": "jobs.sweep", "mlflow.source.type": "LOCAL"}


def _transient(exc: BaseException) -> bool:
    """Worth retrying: connection trouble, timeouts, a locked SQLite file, server 5xx."""
    permanent = ("INVALID_PARAMETER_VALUE", "RESOURCE_DOES_NOT_EXIST", "RESOURCE_ALREADY_EXISTS",
                 "BAD_REQUEST", "PERMISSION_DENIED", "UNAUTHENTICATED", "INVALID_STATE")
    code = getattr(exc, "error_code", None)
    return code not in permanent


