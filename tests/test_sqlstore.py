"""jobs.run.sqlstore writes a child run in one transaction per call on the SQLite store: it must
leave exactly the rows MLflow's client API leaves (run, tags, params, metric history, latest
metrics, status) and its bulk reads must return what search_runs and get_metric_history
return. If an MLflow upgrade changes what a run is made of, these tests fail first
(tests/test_liteclient.py checks the rest of the client API it stands in for)."""

from __future__ import annotations

import json
import math
import sqlite3
import time

import numpy as np
import pytest
from conftest import SMOKE
from mlflow.tracking import MlflowClient

from jobs import vocab
from jobs.run import sqlstore, tracking
from jobs.run.config import load_sweep

NOW = 1_700_000_000_000


def payload(n_blocks: int = 4, bad: bool = False) -> dict:
    reward = [float(i) for i in range(n_blocks)]
    if bad:  # MLflow stores NaN as is_nan and infinities as the largest floats
        reward[1], reward[2] = math.nan, math.inf
    return {"result": {"final_performance": 1.5, "total_performance": -2.0, "cpu_time_s": 0.25,
                       "updates_per_step": 13.0, "goals": 7, "curve": reward,
                       "cpu_curve": [0.01] * n_blocks,
                       "block_ends": [(i + 1) * 1000 for i in range(n_blocks)]},
            "optimum": 3.0, "shortest_path": 11, "worker": {"host": "h", "pid": 42}}


@pytest.fixture
def trackers(tmp_store, monkeypatch):
    """(MLflow's client API's tracker, sqlstore's tracker) on one store, clocks fixed."""
    monkeypatch.setattr(vocab, "now_ms", lambda: NOW)  # the one clock of tracking and sqlstore
    sweep = load_sweep([*SMOKE, *tmp_store.overrides])
    fast = tracking.Tracker(sweep.tracking)
    fast.ensure_experiment()
    assert fast.sql is not None, "the default SQLite store takes the one-transaction path"
    slow = mlflow_tracker(sweep.tracking)
    slow.ensure_experiment()
    return slow, fast, sweep.specs


def mlflow_tracker(opts) -> tracking.Tracker:
    """A tracker that goes through MLflow's own client only, for comparison."""
    tracker = tracking.Tracker(opts)
    tracker._client = MlflowClient(tracking_uri=tracker.uri)
    tracker._sql = None
    return tracker


def rows(db: str, run_id: str) -> dict[str, list]:
    """Every row naming the run, in every table that has a run_uuid column (so a table a
    newer MLflow fills on run creation shows up too), without the run id itself."""
    con = sqlite3.connect(db)
    out = {}
    try:
        for (table,) in con.execute("select name from sqlite_master where type='table'"):
            columns = [c[1] for c in con.execute(f"pragma table_info({table})")]
            if "run_uuid" not in columns:
                continue
            found = con.execute(f"select * from {table} where run_uuid = ?", (run_id,)).fetchall()
            out[table] = sorted(tuple(v for c, v in zip(columns, r, strict=True)
                                      if c not in ("run_uuid", "artifact_uri", "start_time",
                                                   "end_time")) for r in found)
    finally:
        con.close()
    return {t: r for t, r in out.items() if r}


def normalized(db: str, run_id: str, other_id: str) -> dict[str, list]:
    """rows(), with the other run's id where a value names the run (none should)."""
    return {t: [tuple(other_id if v == run_id else v for v in r) for r in rs]
            for t, rs in rows(db, run_id).items()}


def db_path(tracker) -> str:
    return str(vocab.sqlite_path(tracker.uri))


def test_a_finished_child_run_is_the_same_rows_as_through_the_client(trackers):
    slow, fast, specs = trackers
    parent = slow.start_parent(name="p", tags={}, params={"a": 1}, artifacts={})
    for bad in (False, True):
        ids = []
        for tracker in (slow, fast):
            run_id = tracker.start_child(specs[0], parent, {"qlambda.preset": "smoke"})
            tracker.finish_child(run_id, specs[0], payload(bad=bad), attempts=2)
            ids.append(run_id)
        a, b = ids
        assert normalized(db_path(slow), a, b) == rows(db_path(slow), b)
        client = slow.client
        ra, rb = client.get_run(a), client.get_run(b)
        assert (ra.data.params, ra.data.tags) == (rb.data.params, rb.data.tags)
        assert repr(sorted(ra.data.metrics.items())) == repr(sorted(rb.data.metrics.items()))
        assert (ra.info.status, ra.info.lifecycle_stage, ra.info.user_id, ra.info.run_name) == \
            (rb.info.status, rb.info.lifecycle_stage, rb.info.user_id, rb.info.run_name)
        assert rb.info.artifact_uri == ra.info.artifact_uri.replace(a, b)
        assert rb.info.end_time >= rb.info.start_time > 0
        for key in ra.data.metrics:
            ha = [(m.key, m.value, m.timestamp, m.step) for m in client.get_metric_history(a, key)]
            hb = [(m.key, m.value, m.timestamp, m.step) for m in client.get_metric_history(b, key)]
            assert repr(ha) == repr(hb), key  # repr: NaN equals NaN


def test_failed_and_killed_child_runs_are_the_same_rows_too(trackers):
    slow, fast, specs = trackers
    parent = slow.start_parent(name="p", tags={}, params={}, artifacts={})
    ids = {}
    for name, tracker in (("slow", slow), ("fast", fast)):
        failed = tracker.start_child(specs[1], parent, {})
        tracker.fail_child(failed, specs[1], "ValueError: no", "Traceback ...", attempts=3)
        killed = tracker.start_child(specs[2], parent, {})
        tracker.kill_child(killed, specs[2])
        ids[name] = (failed, killed)
    for a, b in zip(ids["slow"], ids["fast"], strict=True):
        assert normalized(db_path(slow), a, b) == rows(db_path(slow), b)
    assert slow.client.get_run(ids["fast"][0]).info.status == "FAILED"
    assert slow.client.get_run(ids["fast"][1]).info.status == "KILLED"
    names = {f.path for f in slow.client.list_artifacts(ids["fast"][0])}
    assert "error.txt" in names


def test_a_repeated_finish_is_harmless_and_a_changed_param_is_refused(trackers):
    _, fast, specs = trackers
    parent = fast.start_parent(name="p", tags={}, params={}, artifacts={})
    run_id = fast.start_child(specs[0], parent, {})
    fast.finish_child(run_id, specs[0], payload(), attempts=1)
    before = rows(db_path(fast), run_id)
    fast.finish_child(run_id, specs[0], payload(), attempts=1)  # a replay of the same result
    assert rows(db_path(fast), run_id) == before
    with pytest.raises(sqlstore.StoreError, match="Changing param values"):
        fast.sql.finish_run(run_id, [], [sqlstore.Param("seed", "999")], [], "FAILED")
    assert rows(db_path(fast), run_id) == before, \
        "a refused write leaves nothing behind (its status update rolled back too)"


def test_the_writers_connection_closes_with_the_stores_engines_and_reopens_on_use(trackers):
    """dispose_engines (the command's exit) closes the writer's own connection, so the WAL is
    folded in; a write after it opens another. A connection left in a transaction (an
    interrupt between two statements) is rolled back by the next write, not retried for
    ever."""
    _, fast, specs = trackers
    parent = fast.start_parent(name="p", tags={}, params={}, artifacts={})
    run_id = fast.start_child(specs[0], parent, {})
    connection = fast.sql._connection
    sqlstore.dispose_engines(db_path(fast))
    with pytest.raises(sqlite3.ProgrammingError):
        connection.execute("select 1")
    fast.finish_child(run_id, specs[0], payload(), attempts=1)
    assert fast.client.get_run(run_id).info.status == "FINISHED"
    fast.sql._connection.execute("BEGIN IMMEDIATE")  # as if interrupted mid-transaction
    other = fast.start_child(specs[1], parent, {})
    assert fast.client.get_run(other).info.status == "RUNNING"


def test_the_writers_transactions_have_mlflows_sqlite_settings(trackers):
    """The writer's own connection has MLflow's per-session pragmas and the engine's
    synchronous=NORMAL (the store is in WAL mode): every transaction, first or later, runs
    with them."""
    _, fast, _ = trackers
    for _ in range(2):
        with fast.sql._transaction() as connection:
            got = [connection.execute(f"PRAGMA {name}").fetchone()[0]
                   for name in ("foreign_keys", "busy_timeout", "journal_mode", "synchronous")]
            assert got == [1, 20000, "wal", 1], \
                f"foreign_keys, busy_timeout, journal_mode, synchronous: {got}"


def test_a_metric_series_is_checked_as_mlflow_checks_a_metric(trackers):
    _, fast, specs = trackers
    parent = fast.start_parent(name="p", tags={}, params={}, artifacts={})
    run_id = fast.start_child(specs[0], parent, {})
    before = rows(db_path(fast), run_id)
    bad_name = tracking.Series("a//b", np.ones(2), np.arange(2), NOW)
    with pytest.raises(sqlstore.StoreError, match="a//b"):
        fast.sql.finish_run(run_id, [bad_name], [], [], "FINISHED")
    ragged = tracking.Series("r", np.ones(3), np.arange(2), NOW)
    with pytest.raises(sqlstore.StoreError, match="3 values for 2 steps"):
        fast.sql.finish_run(run_id, [ragged], [], [], "FINISHED")
    assert rows(db_path(fast), run_id) == before, "a refused series leaves nothing behind"


def test_a_deleted_run_or_experiment_is_refused_as_mlflow_refuses_it(trackers):
    _, fast, specs = trackers
    parent = fast.start_parent(name="p", tags={}, params={}, artifacts={})
    run_id = fast.start_child(specs[0], parent, {})
    fast.client.delete_run(run_id)
    with pytest.raises(tracking.TrackingError, match="must be in the 'active' state"):
        fast.finish_child(run_id, specs[0], payload(), attempts=1)
    fast.client.delete_experiment(fast.experiment_id)
    with pytest.raises(tracking.TrackingError, match="must be in the 'active' state"):
        fast.start_child(specs[1], parent, {})


def test_bulk_curves_are_what_get_metric_history_returns(trackers):
    _, fast, specs = trackers
    parent = fast.start_parent(name="p", tags={}, params={}, artifacts={})
    ids = []
    for i, spec in enumerate(specs[:3]):
        run_id = fast.start_child(spec, parent, {})
        fast.finish_child(run_id, spec, payload(n_blocks=3 + i, bad=i == 1), attempts=1)
        ids.append(run_id)
    ids.append(fast.start_child(specs[3], parent, {}))  # no curves at all
    for key in (vocab.C_REWARD, vocab.C_CPU):
        bulk = fast.sql.curves(ids, key, chunk=2)
        assert all(bulk.get(run_id) for run_id in ids[:3]), f"no {key} read back"
        for run_id in ids:
            one = fast.client.get_metric_history(run_id, key)
            got = bulk.get(run_id, [])
            assert repr([(m.value, m.timestamp, m.step) for m in got]) == \
                repr([(m.value, m.timestamp, m.step) for m in one])


def test_child_runs_are_what_search_runs_returns(trackers):
    slow, fast, specs = trackers
    parent = fast.start_parent(name="p", tags={}, params={}, artifacts={})
    other = fast.start_parent(name="q", tags={}, params={}, artifacts={})
    for i, spec in enumerate(specs):
        run_id = fast.start_child(spec, other if i == 4 else parent, {"qlambda.preset": "s"})
        if i % 3 == 0:
            fast.finish_child(run_id, spec, payload(bad=i == 3), attempts=1)
        elif i == 2:
            fast.client.delete_run(run_id)  # a deleted run is no child any more
    query = f"tags.`{vocab.TAG_PARENT}` = '{parent}'"
    expected = slow.client.search_runs([slow.experiment_id], query, max_results=1000,
                                       order_by=["attributes.start_time ASC"])
    got = fast.sql.child_runs(fast.experiment_id, parent)
    assert [r.info.run_id for r in got] == [r.info.run_id for r in expected]
    assert len(got) == len(specs) - 2
    for a, b in zip(got, expected, strict=True):
        assert same_run(a, b)


INFO = ("run_id", "run_name", "experiment_id", "user_id", "status", "start_time", "end_time",
        "lifecycle_stage", "artifact_uri")


def same_run(a, b) -> bool:
    """Two runs (sqlstore's and MLflow's entities) with the same info and data."""
    assert {f: getattr(a.info, f) for f in INFO} == {f: getattr(b.info, f) for f in INFO}
    assert (a.data.params, a.data.tags) == (b.data.params, b.data.tags)
    assert repr(sorted(a.data.metrics.items())) == repr(sorted(b.data.metrics.items()))
    return True


def test_the_look_for_rival_sweeps_is_what_the_clients_searches_find(trackers):
    """Tracker.rivals decides whether a sweep checks every lease: on the SQLite store it asks
    one query where the client asks two searches. Both must say the same of every kind of
    other run: none, a sweep that ended before this one planned or after, one whose driver
    is gone or fell silent or is at work elsewhere, a deleted one, a child run."""
    slow, fast, specs = trackers
    mine = fast.start_parent(name="mine", tags={}, params={"a": 1}, artifacts={})
    now_ms = int(time.time() * 1000)
    for tracker in (slow, fast):
        tracker.planned_ms = now_ms - 60_000

    def verdicts(expected: bool, what: str) -> None:
        got = {"client": slow.rivals(mine), "sqlstore": fast.rivals(mine)}
        assert got == {"client": expected, "sqlstore": expected}, what

    verdicts(False, "a sweep alone (its own parent RUNNING, its driver this process)")
    fast.start_child(specs[0], mine, {})
    verdicts(False, "its own RUNNING child run")
    before = fast.start_parent(name="before", tags={}, params={}, artifacts={})
    fast.client.set_terminated(before, vocab.FINISHED, end_time=now_ms - 120_000)
    verdicts(False, "a sweep that ended before this one planned")
    gone = fast.start_parent(name="gone", tags={}, params={}, artifacts={})
    verdicts(False, "a RUNNING sweep whose driver is gone (this process: its sweeps are over)")
    elsewhere = fast.start_parent(name="elsewhere", tags={}, params={}, artifacts={})
    fast.client.set_tag(elsewhere, vocab.TAG_DRIVER, "elsewhere.invalid:1")
    fast.client.set_tag(elsewhere, vocab.TAG_HEARTBEAT, f"{time.time() - 2 * vocab.LEASE_S:.0f}")
    verdicts(False, "a RUNNING sweep of another host whose heartbeat stopped")
    fast.client.set_tag(elsewhere, vocab.TAG_HEARTBEAT, f"{time.time():.0f}")
    verdicts(True, "a RUNNING sweep at work on another host")
    fast.client.delete_run(elsewhere)
    verdicts(False, "a deleted sweep")
    fast.client.set_terminated(gone, vocab.FAILED, end_time=int(time.time() * 1000))
    verdicts(True, "a sweep that ended since this one planned")


def test_experiment_opens_on_runs_in_mlflow_ui(tmp_store):
    """MLflow 3's UI shows an experiment without mlflow.experimentKind in its GenAI view,
    runs hidden; the sweep's experiment carries the kind that opens it on the runs table,
    also when the experiment was created elsewhere without it."""
    sweep = load_sweep([*SMOKE, *tmp_store.overrides])
    tracker = tracking.Tracker(sweep.tracking)
    exp_id = tracker.ensure_experiment()
    tags = tracker.client.get_experiment(exp_id).tags
    assert tags.get("mlflow.experimentKind") == "custom_model_development", tags
    tracker.client.delete_experiment_tag(exp_id, "mlflow.experimentKind")
    tracking.Tracker(sweep.tracking).ensure_experiment()
    tags = tracker.client.get_experiment(exp_id).tags
    assert tags.get("mlflow.experimentKind") == "custom_model_development", \
        "an existing experiment without the kind is tagged when a sweep opens it"
    view = json.loads(tags["mlflow.sharedViewState.qlambda-grid"])
    columns = json.loads(view["state"])["selectedColumns"]
    assert "tags.`qlambda.system`" in columns and "metrics.`total_performance`" in columns, view
    assert vocab.ui_runs_url("http://127.0.0.1:5000", exp_id).endswith(
        f"#/experiments/{exp_id}/runs?workflowType=machine_learning&viewStateShareKey=qlambda-grid")
