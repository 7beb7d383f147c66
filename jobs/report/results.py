"""A report's MLflow side: read a sweep's child runs back from the store into plain records,
sort out which may be averaged into Table 1 (``prepare``), and log a built report to the
sweep's parent run (``log``). The store's client (jobs.run.liteclient: on the local SQLite
store MLflow's tables without MLflow) is imported by the functions that use it, so the
records and this module import without it.

Only what the store holds is used, so a table can be rebuilt long after the sweep on another
machine. The sweep's runs are its child runs plus the FINISHED runs of earlier sweeps it
reused by their key (its ``runs.json`` lists them). A run enters the table only if it
FINISHED with every metric Table 1 needs, carries the sweep's results version, and the
sweep's code version unless the sweep itself reused it (or the caller accepts other code
versions); every other run is kept as an ``Excluded`` with its reason, and grid points
without any run are listed as missing, so a report says what it left out instead of
averaging it in silently.

CPU times are compared only when one code version on one host measured them: the sweep's
code version, on the host that timed most of the sweep's runs of that version (else the
sweep's own host). A run in the table timed otherwise (a reused run of older code, a run of
another host) keeps its learning figures in the table, and its CPU time is left out of
every CPU figure and of claims 1-4 (``Selection.timed_elsewhere``, with the reason), until it
is re-timed (``apply_retimings``: jobs.table1's rerun_timings).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import tempfile
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

# The store is read and written through jobs.run.liteclient, imported by the functions that
# use it: on the local SQLite store MLflow is never imported (2.6 CPU-s, pandas among it), and
# the report's standby process builds a report from the records the sweep's process read
# (``prepare``) without touching the store
from jobs import vocab
from jobs.errors import UserError
from jobs.run.grid import REPORTS, parse_sweep

REQUIRED_METRICS = (vocab.M_FINAL, vocab.M_TOTAL, vocab.M_CPU)
FIGURE_CURVES = (vocab.C_REWARD, vocab.C_CPU)  # the curves Figures 4A and 4B need
PROBE_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class RecordedSweep:
    """The parent run of a sweep."""

    tracking_uri: str
    experiment_id: str
    experiment_name: str
    run_id: str
    run_name: str
    status: str
    start_time: int  # ms since the epoch
    tags: dict[str, str]
    params: dict[str, str]

    @property
    def preset(self) -> str:
        return self.tags.get(vocab.TAG_PRESET, "?")

    @property
    def sweep_id(self) -> str:
        return self.tags.get(vocab.TAG_SWEEP_ID, "?")

    @property
    def code_version(self) -> str | None:
        return self.tags.get(vocab.TAG_CODE_VERSION)

    @property
    def results_version(self) -> str | None:
        return self.tags.get(vocab.TAG_RESULTS_VERSION)

    @property
    def git_commit(self) -> str | None:
        return self.tags.get(vocab.TAG_GIT_COMMIT)

    @property
    def planned_points(self) -> int | None:
        """How many grid points the sweep has, if it said so (param ``runs``)."""
        raw = self.params.get(vocab.P_RUNS)
        try:
            return int(raw) if raw is not None else None
        except ValueError:
            return None


@dataclass(frozen=True)
class Point:
    """One child run: a system on one maze with one seed."""

    run_id: str
    status: str
    system: str  # the paper's name: "Fast Q(0.9)"
    row: str  # its Table 1 row: the name, plus any setting that tells rows apart ("β=0.2")
    algorithm: str
    lam: float
    beta: float
    maze_index: int
    seed: int
    run_key: str
    code_version: str | None
    results_version: str | None
    start_time: int
    params: dict[str, str]
    metrics: dict[str, float]
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    reused: bool = False  # a FINISHED run of an earlier sweep that this sweep skipped to
    host: str | None = None  # where its CPU time was measured (the worker tag's host)
    timed_by: str | None = None  # the code version that measured it, if not code_version's
    timed_here: bool = True  # its CPU time is comparable with the sweep's (select sets it)

    @property
    def describe(self) -> str:
        return f"{self.row}, maze {self.maze_index}, seed {self.seed}"

    @property
    def timing_version(self) -> str | None:
        """The code version that measured its CPU time."""
        return self.timed_by or self.code_version


@dataclass(frozen=True)
class Excluded:
    point: Point
    reason: str
    superseded: bool = False  # its grid point (run key) has a run in the table all the same


@dataclass(frozen=True)
class Selection:
    """Which child runs Table 1 averages, and everything it leaves out, with reasons."""

    included: list[Point]
    excluded: list[Excluded]
    missing: list[str]  # grid points without any run ("PW Q(0.9), maze 3, seed 0")
    expected: int | None  # grid points the sweep planned (None: it did not say)
    timed_elsewhere: list[Excluded] = field(default_factory=list)  # runs in the table whose
    # CPU time is left out: another code version or host measured it
    timing_reference: tuple[str | None, str | None] = (None, None)  # (code version, host)

    @property
    def reused(self) -> list[Point]:
        """Included runs that earlier sweeps made (the sweep skipped their grid points)."""
        return [p for p in self.included if p.reused]

    def code_versions(self) -> Counter:
        return Counter(p.code_version for p in self.included)

    @property
    def partial(self) -> bool:
        """Some grid point has no run in the table."""
        return bool(self.gaps or self.missing) or (
            self.expected is not None and len(self.included) < self.expected)

    @property
    def gaps(self) -> list[Excluded]:
        """Left-out runs whose grid point has no other run in the table."""
        return [e for e in self.excluded if not e.superseded]

    def reasons(self) -> Counter:
        return Counter(e.reason.split(":")[0] for e in self.gaps)


# --- connecting -----------------------------------------------------------------------------


def check_reachable(tracking_uri: str) -> None:
    """Fail fast, in one line, where MLflow would create an empty store or retry for minutes."""
    path = vocab.sqlite_path(tracking_uri)
    if path is not None and not path.is_file():
        raise UserError(f"no MLflow store at {tracking_uri} (file {path} does not exist; "
                        "run `python -m jobs.sweep` first, or pass --tracking-uri)")
    if vocab.is_http(tracking_uri):
        try:
            vocab.probe_health(tracking_uri, PROBE_TIMEOUT_S)  # any answer: a server is there
        except (OSError, ValueError) as err:
            reason = getattr(err, "reason", err)
            raise UserError(
                f"cannot reach MLflow tracking server {tracking_uri}: {reason}") from None


@contextlib.contextmanager
def quiet_mlflow():
    """No progress bars from MLflow's artifact transfers while we read or log (a report's
    output is its table), restoring the caller's setting afterwards."""
    name = "MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR"
    before = os.environ.get(name)
    os.environ[name] = "false"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = before


def client_for(tracking_uri: str):
    """The store's client: on the local SQLite store jobs.run.liteclient's (no MLflow import),
    else MLflow's."""
    from jobs.run import liteclient

    check_reachable(tracking_uri)
    return liteclient.client_for(tracking_uri)


def _sql_reader(client):
    """The SQLite store's reader (jobs.run.sqlstore.SqlWriter) of ``client``, or None."""
    from jobs.run import liteclient, sqlstore

    if isinstance(client, liteclient.LiteClient):
        return client.writer
    return sqlstore.SqlWriter.for_client(client)


# --- finding the sweep ----------------------------------------------------------------------


def find_sweep(client, tracking_uri: str, experiment_name: str | None,
               parent_run_id: str | None) -> RecordedSweep:
    """The named parent run, or the latest sweep of ``experiment_name``."""
    if parent_run_id:
        try:
            run = client.get_run(parent_run_id)
        except Exception as exc:
            from jobs.run.sqlstore import is_store_error

            if not is_store_error(exc):
                raise
            raise UserError(f"no run {parent_run_id!r} in {tracking_uri}") from None
        experiment = client.get_experiment(run.info.experiment_id)
        if experiment_name and experiment.name != experiment_name:
            raise UserError(f"run {parent_run_id} belongs to experiment {experiment.name!r}, "
                              f"not {experiment_name!r}")
        if run.data.tags.get(vocab.TAG_ROLE) != vocab.ROLE_SWEEP:
            raise UserError(f"run {parent_run_id} is not a sweep's parent run "
                              f"(tag {vocab.TAG_ROLE} is "
                              f"{run.data.tags.get(vocab.TAG_ROLE)!r}, not {vocab.ROLE_SWEEP!r})")
        return _sweep(tracking_uri, experiment, run)
    name = experiment_name or vocab.DEFAULT_EXPERIMENT
    experiment = client.get_experiment_by_name(name)
    if experiment is None:
        names = sorted(e.name for e in client.search_experiments())
        raise UserError(f"no experiment {name!r} in {tracking_uri} "
                          f"(experiments: {', '.join(names) or 'none'})")
    runs = client.search_runs(
        [experiment.experiment_id], f"tags.`{vocab.TAG_ROLE}` = '{vocab.ROLE_SWEEP}'",
        max_results=1, order_by=["attributes.start_time DESC"])
    if not runs:
        raise UserError(f"experiment {name!r} in {tracking_uri} has no sweep "
                          "(run `python -m jobs.sweep` first)")
    return _sweep(tracking_uri, experiment, runs[0])


def _sweep(tracking_uri, experiment, run) -> RecordedSweep:
    return RecordedSweep(
        tracking_uri=tracking_uri, experiment_id=experiment.experiment_id,
        experiment_name=experiment.name, run_id=run.info.run_id,
        run_name=run.info.run_name or "", status=run.info.status,
        start_time=run.info.start_time or 0, tags=dict(run.data.tags),
        params=dict(run.data.params))


# --- reading child runs -----------------------------------------------------------------


def child_runs(client, sweep: RecordedSweep) -> list:
    """Every live child run of the sweep's parent (all pages; on a SQLite store read with
    a few queries: ``jobs.run.sqlstore.SqlWriter.child_runs``)."""
    reader = _sql_reader(client)
    if reader is not None:
        return reader.child_runs(sweep.experiment_id, sweep.run_id)
    query = f"tags.`{vocab.TAG_PARENT}` = '{sweep.run_id}'"
    runs, token = [], None
    while True:
        page = client.search_runs([sweep.experiment_id], query, max_results=1000,
                                  order_by=["attributes.start_time ASC"], page_token=token)
        runs.extend(page)
        token = page.token
        if not token:
            return runs


def _float(text: str | None, default: float = math.nan) -> float:
    try:
        return float(text) if text not in (None, "", "None") else default
    except ValueError:
        return default


def _int(text: str | None, default: int = -1) -> int:
    value = _float(text)
    return default if math.isnan(value) else int(value)


def host_of(worker: str | None) -> str | None:
    """The host of a worker tag, ``host:pid``."""
    if not worker:
        return None
    host, _, pid = worker.rpartition(":")
    return (host if pid.isdigit() else worker) or None


def to_point(run) -> Point:
    """A child run as a plain record (curves are read separately: see ``with_curves``)."""
    tags, params = run.data.tags, run.data.params
    algorithm = params.get("algorithm", "?")
    lam = _float(params.get("lam"), 0.0)
    system = tags.get(vocab.TAG_SYSTEM)
    if not system:
        system = vocab.system_name(algorithm, lam)
    return Point(
        run_id=run.info.run_id, status=run.info.status, system=system, row=system,
        algorithm=algorithm,
        lam=lam, beta=_float(params.get("beta"), 0.0),
        maze_index=_int(params.get("maze_index")), seed=_int(params.get("seed")),
        run_key=tags.get(vocab.TAG_RUN_KEY, ""),
        code_version=tags.get(vocab.TAG_CODE_VERSION),
        results_version=tags.get(vocab.TAG_RESULTS_VERSION),
        start_time=run.info.start_time or 0, params=dict(params),
        metrics=dict(run.data.metrics), host=host_of(tags.get(vocab.TAG_WORKER)))


def with_curves(client, points: Iterable[Point], names: Sequence[str] = FIGURE_CURVES,
                threads: int = 8) -> list[Point]:
    """The points with their step-metric curves (step = environment steps) read back. On a
    SQLite store one query per curve for all runs (``jobs.run.sqlstore.SqlWriter.curves``);
    elsewhere one request per run and curve, several at a time (a tracking server answers in
    parallel)."""
    points = list(points)
    reader = _sql_reader(client)
    if reader is not None:
        curves = _bulk_curves(reader, [p.run_id for p in points], names)
    else:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            curves = list(pool.map(lambda p: _curves(client, p.run_id, names), points))
    return [replace(p, curves=c) for p, c in zip(points, curves, strict=True)]


def _bulk_curves(reader, run_ids: list[str], names: Sequence[str]) -> list[dict]:
    histories = {name: reader.curves(run_ids, name) for name in names}
    return [_as_curves({name: histories[name].get(run_id, []) for name in names})
            for run_id in run_ids]


def _curves(client, run_id: str, names: Sequence[str]) -> dict:
    return _as_curves({name: client.get_metric_history(run_id, name) for name in names})


def _as_curves(histories: dict[str, list]) -> dict:
    """name -> (steps, values) sorted by step, for each curve with any point."""
    out = {}
    for name, history in histories.items():
        if history:
            steps = np.array([m.step for m in history], dtype=np.int64)
            values = np.array([m.value for m in history], dtype=np.float64)
            order = np.argsort(steps, kind="stable")
            out[name] = (steps[order], values[order])
    return out


# --- deciding what may be averaged ------------------------------------------------------


def exclusion_reason(point: Point, sweep: RecordedSweep, accept_code_versions: bool) -> str | None:
    """Why ``point`` must stay out of Table 1, or None if it may go in."""
    if point.status != "FINISHED":
        return f"{point.status}: the run did not finish"
    if point.results_version != sweep.results_version:
        return (f"other results version: {point.results_version} "
                f"(the sweep's is {sweep.results_version})")
    # A run another sweep made, which this one reused by its key (same results version,
    # so the same meaning), counts; a run of another code version that nothing vouches for
    # does not, unless asked. Either way the table's header names every code version in it.
    if (point.code_version != sweep.code_version and not point.reused
            and not accept_code_versions):
        return f"other code version: {point.code_version} (the sweep's is {sweep.code_version})"
    absent = [m for m in REQUIRED_METRICS if m not in point.metrics]
    if absent:
        return f"incomplete: no metric {', '.join(absent)}"
    return None


# Settings that make two runs of one system different rows of Table 1 when they vary.
ROW_SETTINGS = (("beta", "β"), ("gamma", "γ"), ("alpha0", "α0"), ("trace", "trace"),
                ("cutoff", "ε"), ("rescale_threshold", "rescale"), ("steps", "steps"),
                ("maze_size", "size"), ("maze_blocked", "blocked"), ("maze_seed", "maze seed"),
                ("monitor_every", "block"), ("final_window", "window"))


def label_rows(points: Sequence[Point]) -> list[Point]:
    """Give each point its Table 1 row: the system's name, plus the settings that vary among
    that system's runs (a λ × β grid has several Fast Q(0.9) rows: "Fast Q(0.9), β=0.2")."""
    by_system = defaultdict(list)
    for point in points:
        by_system[point.system].append(point)
    out = []
    for system, group in by_system.items():
        varying = [(name, short) for name, short in ROW_SETTINGS
                   if len({p.params.get(name) for p in group}) > 1]
        for point in group:
            suffix = ", ".join(f"{short}={point.params.get(name)}" for name, short in varying)
            out.append(replace(point, row=f"{system}, {suffix}" if suffix else system))
    return out


def select(points: Sequence[Point], sweep: RecordedSweep, *, accept_code_versions: bool = False,
           missing: list[str] | None = None, expected: int | None = None) -> Selection:
    """Split runs into those Table 1 averages and those it reports as left out.

    ``missing``: the grid points without a run, if the sweep's listing says which; else
    they are inferred from the runs (``missing_points``).
    """
    points = label_rows(points)
    excluded, latest = [], {}
    for point in points:
        reason = exclusion_reason(point, sweep, accept_code_versions)
        if reason:
            excluded.append(Excluded(point, reason))
            continue
        key = point.run_key or point.run_id
        previous = latest.get(key)
        if previous is not None:  # the same grid point twice (a rerun): keep the newest
            older, latest[key] = sorted((previous, point), key=lambda p: p.start_time)
            excluded.append(Excluded(older, f"duplicate: the newer run {latest[key].run_id} "
                                            "has the same run key"))
        else:
            latest[key] = point
    included = sorted(latest.values(), key=lambda p: (p.row, p.maze_index, p.seed))
    keys = {p.run_key for p in included if p.run_key}
    excluded = [replace(e, superseded=e.point.run_key in keys) for e in excluded]
    if missing is None:
        missing = missing_points(points)
    return mark_timings(Selection(included, excluded, missing,
                                  expected if expected is not None else sweep.planned_points),
                        sweep)


def timing_reference(points: Sequence[Point],
                     sweep: RecordedSweep) -> tuple[str | None, str | None]:
    """(code version, host) whose CPU times may be compared: the sweep's code version, and the
    host that timed most of the runs it timed (on a tie, the first in name order), else the
    host the sweep ran on."""
    code = sweep.code_version
    hosts = Counter(p.host for p in points if p.timing_version == code)
    if hosts:
        best = max(hosts.values())
        return code, sorted((h for h, n in hosts.items() if n == best), key=str)[0]
    return code, sweep.tags.get(vocab.TAG_HOST)


def timing_reason(point: Point, reference: tuple[str | None, str | None]) -> str | None:
    """Why ``point``'s CPU time cannot be compared with the reference's, or None."""
    code, host = reference
    if point.timing_version != code:
        return (f"timed by code version {point.timing_version} (the sweep's is {code}); "
                "rerun_timings=true re-times it")
    if point.host != host:
        return f"timed on host {point.host} (the sweep's runs were timed on {host})"
    return None


def mark_timings(selection: Selection, sweep: RecordedSweep) -> Selection:
    """Mark the included runs whose CPU time is comparable (``timed_here``) and list the
    others in ``timed_elsewhere``."""
    reference = timing_reference(selection.included, sweep)
    included, elsewhere = [], []
    for point in selection.included:
        reason = timing_reason(point, reference)
        point = replace(point, timed_here=reason is None)
        included.append(point)
        if reason:
            elsewhere.append(Excluded(point, reason))
    return replace(selection, included=included, timed_elsewhere=elsewhere,
                   timing_reference=reference)


def apply_retimings(selection: Selection, retimed: dict[str, dict],
                    sweep: RecordedSweep) -> Selection:
    """Replace the CPU times (the scalar and the curve) of the runs ``retimed`` holds (run id
    -> {cpu_time_s, cpu_curve, block_ends, host, code_version}), then mark the timings again."""
    points = []
    for point in selection.included:
        timing = retimed.get(point.run_id)
        if timing is not None:
            curves = dict(point.curves)
            if timing.get("cpu_curve") and timing.get("block_ends"):
                curves[vocab.C_CPU] = (np.asarray(timing["block_ends"], dtype=np.int64),
                                        np.cumsum(np.asarray(timing["cpu_curve"], float)))
            point = replace(point, metrics={**point.metrics,
                                            vocab.M_CPU: float(timing["cpu_time_s"])},
                            curves=curves, host=timing.get("host"),
                            timed_by=timing.get("code_version"))
        points.append(point)
    return mark_timings(replace(selection, included=points), sweep)


def missing_points(points: Sequence[Point]) -> list[str]:
    """Grid points without any run: the cross product of the rows, mazes and seeds seen
    (a sweep's grid is such a product) minus those some child run covers, whatever its
    status."""
    cells = {(p.maze_index, p.seed) for p in points}
    covered = defaultdict(set)
    for p in points:
        covered[p.row].add((p.maze_index, p.seed))
    return [f"{row}, maze {maze}, seed {seed}"
            for row in sorted(covered) for maze, seed in sorted(cells)
            if (maze, seed) not in covered[row]]


def read_listing(client, sweep: RecordedSweep) -> list[dict] | None:
    """The sweep's ``runs.json``: every grid point and the run that holds it (None if the
    sweep did not get to write it, e.g. it crashed)."""
    try:
        if vocab.A_RUNS not in {f.path for f in client.list_artifacts(sweep.run_id)}:
            return None
        with tempfile.TemporaryDirectory() as tmp, quiet_mlflow():
            path = client.download_artifacts(sweep.run_id, vocab.A_RUNS, tmp)
            with open(path, encoding="utf-8") as f:
                listing = json.load(f)
    except Exception:  # noqa: BLE001 - absent or unreadable: fall back to the child runs
        return None
    runs = listing.get("runs") if isinstance(listing, dict) else None
    return runs if isinstance(runs, list) else None


def runs_by_id(client, experiment_id: str, run_ids: Sequence[str]) -> list:
    """The live runs among ``run_ids`` (a deleted one is simply absent)."""
    found = []
    for i in range(0, len(run_ids), 100):
        chunk = ", ".join(f"'{r}'" for r in run_ids[i:i + 100])
        found += client.search_runs([experiment_id], f"attributes.run_id IN ({chunk})",
                                    max_results=1000)
    return found


def _listed_point(entry: dict, varying_beta: set[str]) -> str:
    system = str(entry.get("system", "?"))
    beta = f", β={entry.get('beta')}" if system in varying_beta else ""
    return f"{system}{beta}, maze {entry.get('maze_index')}, seed {entry.get('seed')}"


def gather(client, sweep: RecordedSweep) -> tuple[list[Point], list[str] | None, int | None]:
    """The sweep's runs: its child runs and the earlier runs it reused, plus the grid points
    without any run and how many points there are (both None where the sweep did not list
    its grid)."""
    children = [r for r in child_runs(client, sweep)
                if r.data.tags.get(vocab.TAG_ROLE, vocab.ROLE_POINT) == vocab.ROLE_POINT]
    points = [to_point(r) for r in children]
    listing = read_listing(client, sweep)
    if listing is None:
        return points, None, None
    have = {p.run_id for p in points}
    wanted = [e["run_id"] for e in listing if e.get("run_id") and e["run_id"] not in have]
    points += [replace(to_point(r), reused=True)
               for r in runs_by_id(client, sweep.experiment_id, wanted)]
    have = {p.run_id for p in points}
    betas = defaultdict(set)
    for entry in listing:
        betas[str(entry.get("system"))].add(entry.get("beta"))
    varying = {system for system, values in betas.items() if len(values) > 1}
    missing = [_listed_point(e, varying) + (": its run was deleted" if e.get("run_id") else "")
               for e in listing if e.get("run_id") not in have]
    return points, missing, len(listing)


def selection_of(client, sweep: RecordedSweep, *, accept_code_versions: bool = False) -> Selection:
    """The sweep's runs read from the store and sorted into Table 1's and the rest; unlike
    load, a sweep with nothing usable is an empty selection, not an error."""
    points, missing, expected = gather(client, sweep)
    return select(points, sweep, accept_code_versions=accept_code_versions, missing=missing,
                  expected=expected)


def load(tracking_uri: str, experiment_name: str | None, parent_run_id: str | None, *,
         accept_code_versions: bool = False,
         curves: bool = True) -> tuple[RecordedSweep, Selection]:
    """Find the sweep, read its runs (and, unless ``curves`` is False, their curves), and
    select Table 1's runs. Raises UserError on bad input or a sweep with nothing usable."""
    client = client_for(tracking_uri)
    sweep = find_sweep(client, tracking_uri, experiment_name, parent_run_id)
    selection = selection_of(client, sweep, accept_code_versions=accept_code_versions)
    runs = len(selection.included) + len(selection.excluded)  # select places every run
    if not runs:
        raise UserError(f"sweep {sweep.run_id} ({sweep.preset}) in experiment "
                          f"{sweep.experiment_name!r} has no runs")
    if not selection.included:
        counts = ", ".join(f"{n} {why}" for why, n in selection.reasons().items())
        raise UserError(f"sweep {sweep.run_id} has {runs} runs but none can go "
                          f"into Table 1 ({counts})")
    if curves:
        selection = replace(selection, included=with_curves(client, selection.included))
    return sweep, selection


# --- re-timing the runs another code version or host timed (``rerun_timings``) ------------


def retime(sweep, selection, config) -> tuple[dict, list[str]]:
    """Re-run, in this process, every run of ``selection.timed_elsewhere`` (their specs from
    the sweep's recorded ``config``); a re-run must learn exactly what the run recorded
    (final and total performance), and only then is its CPU time kept. Returns the
    re-timings (run id -> cpu_time_s, cpu_curve, block_ends, host, code_version) and notes on
    what could not be re-timed. Needs this process to be the sweep's code version on the
    host that timed its runs."""
    import qlambda  # the learners: only here (the records import without numba)
    from jobs.provenance import code_version

    if not selection.timed_elsewhere:
        return {}, []
    code, host = selection.timing_reference
    here = (code_version(), socket.gethostname())
    if here != (code, host):
        return {}, [f"rerun_timings: nothing re-timed: this process is code version {here[0]} "
                    f"on host {here[1]}, the sweep's timings are code version {code} on host "
                    f"{host}."]
    try:
        specs = {spec.key: spec for spec in parse_sweep(config).specs}
    except Exception as exc:  # noqa: BLE001 - an old or foreign config: say so, do not guess
        return {}, [f"rerun_timings: nothing re-timed: the sweep's {vocab.A_CONFIG} cannot be "
                    f"read as a sweep ({type(exc).__name__}: {exc})."]
    retimed, failed = {}, []
    mazes: dict = {}
    for entry in selection.timed_elsewhere:
        point = entry.point
        spec = specs.get(point.run_key)
        if spec is None:
            failed.append(f"{point.describe}: its run key is not in the sweep's grid")
            continue
        key = tuple(sorted(spec.maze_kwargs().items()))
        maze = mazes.get(key) or mazes.setdefault(key, qlambda.generate_maze(
            **spec.maze_kwargs()))
        result = qlambda.run_one(maze, **spec.run_kwargs())
        recorded = (point.metrics.get(vocab.M_FINAL), point.metrics.get(vocab.M_TOTAL))
        if (result.final_performance, result.total_performance) != recorded:
            failed.append(f"{point.describe}: the re-run learns differently (total "
                          f"{result.total_performance:.6g}, recorded {recorded[1]:.6g})")
            continue
        retimed[point.run_id] = {
            "cpu_time_s": result.cpu_time_s, "cpu_curve": result.cpu_curve.tolist(),
            "block_ends": result.block_ends.tolist(), "host": host, "code_version": code,
            "describe": point.describe,
            "timed_at": datetime.now(UTC).isoformat(timespec="seconds")}
    notes = [f"rerun_timings: {len(retimed)} run(s) re-timed here (code version {code}, host "
             f"{host}, one run at a time in the report's process)."]
    if failed:
        notes.append(f"rerun_timings: {len(failed)} not re-timed: " + "; ".join(failed[:5])
                     + (f"; and {len(failed) - 5} more" if len(failed) > 5 else ""))
    return retimed, notes


# --- a report's MLflow side: the sweep read for its report, the built report logged --------
# The building side (jobs.report.table1, and a preset's own report module: tables, figures,
# claims) takes what ``prepare`` read, plain records, and hands back files and plain data
# (``table1.log_view``). So the sweep's standby process (jobs.report.standby) builds its
# sweep's report without touching the store, from what the sweep's own process read and then
# logs. ``python -m jobs.table1`` does all three in one process.

TABLE1 = "jobs.report.table1"


@dataclass
class Prepared:
    """A sweep read for its report: everything its build needs (plain data: it is pickled
    to the standby)."""

    sweep: RecordedSweep
    selection: Selection
    out_dir: Path
    kind: str = TABLE1  # the module that builds it (``report_module_name``)
    retimed: dict = field(default_factory=dict)  # run id -> its re-timing
    retime_notes: list[str] = field(default_factory=list)


def default_out_dir(tracking_uri: str, parent_run_id: str) -> Path:
    """Beside a local SQLite store, where the sweep puts its reports (<store dir>/reports/
    <parent run id>); for any other store, reports/<parent run id> in the cwd."""
    database = vocab.sqlite_path(tracking_uri)
    if database is not None:
        if database.parent.is_dir() and os.access(database.parent, os.W_OK):
            return database.parent / "reports" / parent_run_id
    return Path("reports") / parent_run_id


def report_module_name(config) -> str:
    """The module that builds a sweep's report, as its recorded config's ``report`` says:
    jobs.report.table1 for ``true`` (Table 1), or ``jobs.report.<name>`` for a preset's own
    (``report: beyond | scale``: its ``build`` and ``summary_text``, without the paper's
    claims). An old sweep without a config is Table 1's."""
    name = config.get("report") if isinstance(config, dict) else None
    if isinstance(name, str) and name != "table1" and name in REPORTS:
        return f"jobs.report.{name}"
    return TABLE1


def wants_retiming(config) -> bool:
    return isinstance(config, dict) and config.get("rerun_timings") is True


def download_json_or_yaml(client, run_id: str, path: str):
    """An artifact of the parent run, parsed (None if it is not there or not readable)."""
    folder = os.path.dirname(path)
    try:
        if path not in {f.path for f in client.list_artifacts(run_id, folder or None)}:
            return None
        with tempfile.TemporaryDirectory() as tmp, quiet_mlflow():
            local = client.download_artifacts(run_id, path, tmp)
            with open(local, encoding="utf-8") as f:
                return json.load(f) if path.endswith(".json") else yaml.safe_load(f)
    except Exception:  # noqa: BLE001 - absent or unreadable: as if not there
        return None


def prepare(tracking_uri: str, experiment_name: str | None, parent_run_id: str | None, *,
            out_dir: str | os.PathLike | None = None, accept_code_versions: bool = False,
            rerun_timings: bool | None = None) -> Prepared:
    """The sweep's runs read and selected, its re-timings applied (those logged earlier, and
    with ``rerun_timings`` new ones: see jobs.report.table1), where its files go and which
    module builds it. Raises UserError (one line) on bad input: no such store, experiment or
    run, or an empty sweep."""
    sweep, selection = load(tracking_uri, experiment_name, parent_run_id,
                            accept_code_versions=accept_code_versions)
    client = client_for(tracking_uri)
    retimed = download_json_or_yaml(client, sweep.run_id,
                                    f"{vocab.A_REPORT_DIR}/{vocab.A_RETIMED}") or {}
    retimed = {k: v for k, v in retimed.items() if isinstance(v, dict) and "cpu_time_s" in v}
    selection = apply_retimings(selection, retimed, sweep)
    config = download_json_or_yaml(client, sweep.run_id, vocab.A_CONFIG)
    notes: list[str] = []
    if rerun_timings is None and selection.timed_elsewhere:
        rerun_timings = wants_retiming(config)
    if rerun_timings and selection.timed_elsewhere:
        if config is None:
            notes.append(f"rerun_timings: nothing re-timed: the sweep recorded no "
                         f"{vocab.A_CONFIG} to take its runs' settings from.")
        else:
            fresh, notes = retime(sweep, selection, config)
            retimed |= fresh
            selection = apply_retimings(selection, retimed, sweep)
    out = Path(out_dir) if out_dir is not None else default_out_dir(tracking_uri, sweep.run_id)
    return Prepared(sweep, selection, out, report_module_name(config), retimed, notes)


def log(view: Mapping[str, Any]) -> None:
    """A built report (``table1.log_view``) logged to its sweep's parent run: every file as
    an artifact under table1/, the table also as an MLflow table, the verdicts as a tag, and
    each claim as a tag (verdict, statistic, interval) and metrics (``claim_<n>_statistic``,
    ``_low``, ``_high``). Rebuilding a report replaces the earlier one instead of appending
    to it."""
    from jobs.run import liteclient
    from jobs.run.sqlstore import Metric, RunTag

    client = liteclient.client_for(view["tracking_uri"])
    run_id = view["run_id"]
    try:
        with quiet_mlflow():
            for path in view["files"]:  # only ours: --out may name a folder holding more
                client.log_artifact(run_id, path, vocab.A_REPORT_DIR)
            _log_table(client, run_id, view["table"])
        now = vocab.now_ms()
        metrics, _, tags = liteclient.entities(
            client, [Metric(k, float(v), now, 0) for k, v in view["metrics"]], (),
            [RunTag(k, v) for k, v in view["tags"]])
        client.log_batch(run_id, metrics=metrics, tags=tags)
    finally:
        if isinstance(client, liteclient.LiteClient):
            client.close()


def _log_table(client, run_id: str, data: dict[str, list]) -> None:
    from jobs.run import liteclient

    existing = {f.path for f in client.list_artifacts(run_id, vocab.A_REPORT_DIR)}
    if vocab.A_TABLE not in existing:
        client.log_table(run_id, data=data, artifact_file=vocab.A_TABLE)
        return
    with tempfile.TemporaryDirectory() as tmp:  # log_table would append: overwrite it
        path = Path(tmp) / Path(vocab.A_TABLE).name
        path.write_text(liteclient.split_json(data), encoding="utf-8")
        client.log_artifact(run_id, str(path), vocab.A_REPORT_DIR)
