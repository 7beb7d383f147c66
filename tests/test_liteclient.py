"""jobs.run.liteclient stands in for MlflowClient on the local SQLite store, so that a sweep never
imports MLflow: every method it offers must leave the rows and files, and return the runs,
experiments and errors, that MlflowClient's does on the same store; where it cannot, it must
hand the call to MLflow or not be used at all. If an MLflow upgrade changes any of that, these
tests fail first."""

from __future__ import annotations

import json
import math
import os
import re
import sqlite3
import subprocess
import sys

import pandas as pd
import pytest
from conftest import SMOKE, subprocess_env
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mlflow.entities import Metric as MlflowMetric
from mlflow.entities import Param as MlflowParam
from mlflow.entities import RunTag as MlflowTag
from mlflow.exceptions import MlflowException
from mlflow.tracking import MlflowClient
from test_sqlstore import normalized, rows, same_run

from jobs import vocab
from jobs.run import liteclient, sqlstore, store_template, tracking
from jobs.run.config import load_sweep
from jobs.run.liteclient import LiteClient
from jobs.run.sqlstore import Metric, Param, RunTag


@pytest.fixture
def store(tmp_path, monkeypatch):
    """A fresh store as a sweep makes it, with (LiteClient, MlflowClient, experiment id)."""
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "runs" / "mlflow.db"
    tracking._create_sqlite_store(path)
    uri = vocab.sqlite_uri(path)
    assert liteclient.usable(uri), "a store made from the template is the lite client's"
    lite, ml = LiteClient(uri), MlflowClient(tracking_uri=uri)
    exp = lite.create_experiment("qlambda", (tmp_path / "runs" / "artifacts").as_uri(),
                                 tags={"k": "v"})
    return lite, ml, exp, str(path)


def either(call):
    """(the error code, or None, and the value) of ``call()``."""
    try:
        return None, call()
    except (MlflowException, sqlstore.StoreError) as exc:
        return exc.error_code, None


# --- what it copies from MLflow --------------------------------------------------------------
def test_the_names_limits_and_codes_are_mlflows():
    from mlflow.protos import databricks_pb2
    from mlflow.store.artifact import local_artifact_repo
    from mlflow.store.tracking import SEARCH_MAX_RESULTS_DEFAULT
    from mlflow.store.tracking.dbmodels import models
    from mlflow.store.tracking.sqlalchemy_store import SqlAlchemyStore
    from mlflow.utils import mlflow_tags, validation
    from mlflow.utils.workspace_utils import DEFAULT_WORKSPACE_NAME

    tables = {sqlstore.RUNS: models.SqlRun, sqlstore.TAGS: models.SqlTag,
              sqlstore.PARAMS: models.SqlParam, sqlstore.METRICS: models.SqlMetric,
              sqlstore.LATEST: models.SqlLatestMetric, sqlstore.EXPERIMENTS: models.SqlExperiment,
              sqlstore.EXPERIMENT_TAGS: models.SqlExperimentTag}
    for name, model in tables.items():
        assert model.__tablename__ == name, f"MLflow's {model.__name__} is {model.__tablename__}"
    assert set(sqlstore.HISTORY_COLUMNS) <= set(models.SqlMetric.__table__.c.keys())
    assert sqlstore.ARTIFACTS_FOLDER == SqlAlchemyStore.ARTIFACTS_FOLDER_NAME
    assert (sqlstore.RUN_NAME_TAG, sqlstore.USER_TAG, sqlstore.PARENT_TAG) == \
        (mlflow_tags.MLFLOW_RUN_NAME, mlflow_tags.MLFLOW_USER, mlflow_tags.MLFLOW_PARENT_RUN_ID)
    assert liteclient.LOGGED_ARTIFACTS_TAG == mlflow_tags.MLFLOW_LOGGED_ARTIFACTS
    assert liteclient.TEMP_PREFIX == local_artifact_repo._TEMP_ARTIFACT_PREFIX
    assert liteclient.DEFAULT_MAX_RESULTS == SEARCH_MAX_RESULTS_DEFAULT
    assert sqlstore.DEFAULT_WORKSPACE == DEFAULT_WORKSPACE_NAME
    assert (sqlstore.MAX_KEY_LENGTH, sqlstore.MAX_PARAM_VALUE, sqlstore.MAX_TAG_VALUE,
            sqlstore.MAX_EXPERIMENT_NAME, sqlstore.MAX_EXPERIMENT_TAG_VALUE) == \
        (validation.MAX_ENTITY_KEY_LENGTH, validation.MAX_PARAM_VAL_LENGTH,
         validation.MAX_TAG_VAL_LENGTH, validation.MAX_EXPERIMENT_NAME_LENGTH,
         validation.MAX_EXPERIMENT_TAG_VAL_LENGTH)
    for code in ("INVALID_PARAMETER_VALUE", "RESOURCE_DOES_NOT_EXIST", "RESOURCE_ALREADY_EXISTS",
                 "BAD_REQUEST", "TEMPORARILY_UNAVAILABLE", "INTERNAL_ERROR"):
        assert getattr(sqlstore, code) == databricks_pb2.ErrorCode.Name(
            getattr(databricks_pb2, code))


def test_the_schema_head_is_the_revision_mlflow_migrates_to(tmp_path):
    from alembic.script import ScriptDirectory
    from mlflow.store.db.utils import _get_alembic_config

    heads = ScriptDirectory.from_config(_get_alembic_config("sqlite://")).get_heads()
    assert [store_template.head_revision()] == heads


KEYS = st.one_of(st.text(alphabet="ab/._- :\\é%", max_size=12), st.sampled_from(
    ["", ".", "..", "/a", "a/", "a//b", "./a", "a" * 250, "a" * 251, "x:y", "ok key"]))
VALUES = st.one_of(st.none(), st.text(max_size=3), st.sampled_from(["v" * 6000, "v" * 6001,
                                                                    "v" * 8000, "v" * 8001]))


def mlflow_verdict(check):
    try:
        return "ok", check()
    except MlflowException:
        return "refused", None


def lite_verdict(check):
    try:
        return "ok", check()
    except sqlstore.StoreError:
        return "refused", None


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=KEYS, value=VALUES)
def test_keys_and_values_are_refused_or_cut_as_mlflow_does(key, value):
    from mlflow.utils import validation

    verdict, kept = mlflow_verdict(lambda: validation._validate_param(key, value))
    ours, mine = lite_verdict(lambda: sqlstore.check_param(Param(key, value)))
    assert (ours, mine and mine.value) == (verdict, kept and kept.value), ("param", key)
    verdict, kept = mlflow_verdict(lambda: validation._validate_tag(key, value))
    ours, mine = lite_verdict(lambda: sqlstore.check_tag(RunTag(key, value)))
    assert (ours, mine and mine.value) == (verdict, kept and kept.value), ("tag", key)
    verdict, _ = mlflow_verdict(lambda: validation._validate_experiment_name(value))
    ours, _ = lite_verdict(lambda: sqlstore.check_experiment(value))
    assert ours == verdict, ("experiment name", value)


@pytest.mark.parametrize("value", [1.5, 0, math.nan, math.inf, None, "1", True])
@pytest.mark.parametrize("timestamp", [0, 1_700_000_000_000, -1, 1.5, "t"])
@pytest.mark.parametrize("step", [0, -3, "s", None])
def test_metrics_are_refused_as_mlflow_refuses_them(value, timestamp, step):
    from mlflow.utils import validation

    verdict, _ = mlflow_verdict(lambda: validation._validate_metric("m", value, timestamp, step))
    ours, _ = lite_verdict(lambda: sqlstore.check_metric("m", value, timestamp, step))
    assert ours == verdict


# --- writes ------------------------------------------------------------------------------------
def write_a_parent(client, exp: str, table_file, extra_file) -> str:
    """What a sweep and its report write on a parent run, through ``client``."""
    run = client.create_run(exp, tags={"mlflow.user": "u", vocab.TAG_ROLE: vocab.ROLE_SWEEP,
                                       vocab.TAG_HEARTBEAT: "1"}, run_name="preset abc")
    run_id = run.info.run_id
    client.log_batch(run_id, params=entities(client, params=[Param("a", "1"),
                                                             Param("long", "x" * 6001)])[1],
                     synchronous=True)
    client.log_text(run_id, "preset: smoke\nsteps: 5\n", "config.yaml")
    client.log_dict(run_id, {"b": [1, 2.5, None], "é": "ü", "when": object}, "provenance.json")
    client.log_dict(run_id, {"runs": [{"key": 1}]}, "sub/runs.yaml")
    client.set_tag(run_id, vocab.TAG_HEARTBEAT, "2")
    client.log_artifact(run_id, str(extra_file), "table1")
    client.log_table(run_id, data=table_file, artifact_file="table1/table1.json")
    metrics, _, tags = entities(client, metrics=[Metric("claim_1_statistic", 1.25, 7, 0),
                                                 Metric("nan", math.nan, 7, 0)],
                                tags=[RunTag("qlambda.claims", "4 PASS"),
                                      RunTag("mlflow.runName", "renamed")])
    client.log_batch(run_id, metrics=metrics, tags=tags)
    client.set_terminated(run_id, "FINISHED")
    return run_id


def entities(client, metrics=(), params=(), tags=()):
    return liteclient.entities(client, metrics, params, tags)


TABLE = {"system": ["Q-learning", "Fast Q(0.9)", "a/b é"], "lambda": [0.0, 0.9, None],
         "n_runs": [2, 2, 1], "mean": [55056.0, 2123.4416639032024, math.nan],
         "certain": [1, None, 0]}


def files(folder) -> dict[str, tuple]:
    """Every file under a run's artifact folder: its bytes (or parsed table) and mode."""
    out = {}
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            rel = str(path.relative_to(folder))
            content = (pd.read_json(path, orient="split") if rel.endswith("table1.json")
                       else path.read_bytes())
            out[rel] = (content, oct(path.stat().st_mode))
    return out


def test_a_parent_run_is_the_same_rows_and_files_as_through_mlflow(store, tmp_path):
    lite, ml, exp, db = store
    extra = tmp_path / "fig2.png"
    extra.write_bytes(b"\x89PNG not really")
    os.chmod(extra, 0o640)  # log_artifact keeps the file's mode, as MLflow's does
    theirs = write_a_parent(ml, exp, TABLE, extra)
    ours = write_a_parent(lite, exp, TABLE, extra)
    assert normalized(db, theirs, ours) == rows(db, ours)
    a, b = (vocab.sqlite_path(vocab.sqlite_uri(db)).parent / "artifacts" / r / "artifacts"
            for r in (theirs, ours))
    fa, fb = files(a), files(b)
    assert fa.keys() == fb.keys()
    for name in fa:
        if name.endswith("table1.json"):  # the same table (pandas writes 10 digits, we 17)
            pd.testing.assert_frame_equal(fa[name][0], fb[name][0], check_exact=False, rtol=1e-9)
            assert fa[name][1] == fb[name][1]
        else:
            assert fa[name] == fb[name], name
    loaded = [ml.load_table(exp, "table1/table1.json", run_ids=[r]) for r in (theirs, ours)]
    pd.testing.assert_frame_equal(*loaded, check_exact=False, rtol=1e-9)
    same_run(ml.get_run(ours), lite.get_run(ours))


def test_experiments_are_made_tagged_and_found_as_mlflow_does(store, tmp_path):
    lite, ml, exp, db = store
    where = (tmp_path / "elsewhere").as_uri()
    made = {"theirs": ml.create_experiment("b", where, tags={"x": "1"}),
            "ours": lite.create_experiment("c", where, tags={"x": "1"})}
    for client, experiment_id in ((ml, made["theirs"]), (lite, made["ours"])):
        client.set_experiment_tag(experiment_id, "x", "2")
        client.set_experiment_tag(experiment_id, "y", "3")
    con = sqlite3.connect(db)
    try:
        found = {name: (con.execute("SELECT artifact_location, lifecycle_stage, workspace FROM "
                                    "experiments WHERE experiment_id = ?", (i,)).fetchall(),
                        sorted(con.execute("SELECT key, value FROM experiment_tags WHERE "
                                           "experiment_id = ?", (i,)).fetchall()))
                 for name, i in made.items()}
    finally:
        con.close()
    assert found["theirs"] == found["ours"]
    for name in ("qlambda", "b", "c", "Default", "none"):
        a, b = ml.get_experiment_by_name(name), lite.get_experiment_by_name(name)
        assert (a is None) == (b is None), name
        if a is not None:
            fields = ("experiment_id", "name", "artifact_location", "lifecycle_stage", "tags",
                      "creation_time", "last_update_time")
            assert {f: getattr(a, f) for f in fields} == {f: getattr(b, f) for f in fields}
    assert either(lambda: ml.get_experiment("99"))[0] == \
        either(lambda: lite.get_experiment("99"))[0] == "RESOURCE_DOES_NOT_EXIST"
    assert either(lambda: ml.create_experiment("qlambda", where))[0] == \
        either(lambda: lite.create_experiment("qlambda", where))[0] == "RESOURCE_ALREADY_EXISTS"


def test_a_missing_or_deleted_run_is_refused_as_mlflow_refuses_it(store):
    lite, ml, exp, _ = store
    assert either(lambda: ml.get_run("0" * 32))[0] == either(lambda: lite.get_run("0" * 32))[0] \
        == "RESOURCE_DOES_NOT_EXIST"
    run_id = lite.create_run(exp, run_name="r").info.run_id
    ml.delete_run(run_id)
    same_run(ml.get_run(run_id), lite.get_run(run_id))  # a deleted run is still there
    for call in (lambda c: c.set_tag(run_id, "k", "v"),
                 lambda c: c.set_terminated(run_id, "FAILED"),
                 lambda c: c.log_batch(run_id, params=entities(c, params=[Param("p", "1")])[1])):
        assert either(lambda c=call: c(ml))[0] == either(lambda c=call: c(lite))[0] == \
            "INVALID_PARAMETER_VALUE"


@pytest.mark.parametrize("metrics, params, tags", [(1000, 0, 0), (1001, 0, 0), (0, 101, 0),
                                                    (0, 0, 101), (950, 30, 30)])
def test_a_batch_is_limited_as_mlflows_client_limits_it_on_this_store(store, metrics, params,
                                                                      tags):
    """MLflow's request limits are its server's: its client on a SQLite store takes a batch of
    any size, and so does the lite client (jobs.run.tracking splits its batches itself)."""
    lite, ml, exp, db = store
    verdicts, ids = [], []
    for client in (ml, lite):
        run_id = client.create_run(exp, run_name="r").info.run_id
        batch = entities(client, [Metric(f"m{i}", 1.0, 1, 0) for i in range(metrics)],
                         [Param(f"p{i}", "v") for i in range(params)],
                         [RunTag(f"t{i}", "v") for i in range(tags)])
        verdicts.append(either(lambda c=client, r=run_id, b=batch: c.log_batch(r, *b))[0])
        ids.append(run_id)
    assert verdicts == [None, None], verdicts
    assert normalized(db, *ids) == rows(db, ids[1]), "the same rows, none dropped"


def test_run_names_and_start_times_are_taken_as_mlflow_takes_them(store):
    lite, ml, exp, db = store
    def mismatched(c):
        return either(lambda: c.create_run(exp, tags={"mlflow.runName": "b"}, run_name="a"))[0]

    assert mismatched(ml) == mismatched(lite) == "INVALID_PARAMETER_VALUE"
    for client in (ml, lite):
        made = [client.create_run(exp, run_name=""), client.create_run(exp, start_time=0,
                                                                       run_name="t"),
                client.create_run(exp, tags={"mlflow.runName": "from tag"})]
        assert made[0].info.run_name, "an empty name is made up"
        assert made[1].info.start_time > 0, "a start time of 0 is now"
        assert ml.get_run(made[2].info.run_id).info.run_name == "from tag"
    ids = []
    for client in (ml, lite):
        run_id = client.create_run(exp, run_name="kept").info.run_id
        client.set_tag(run_id, "mlflow.runName", "")  # MLflow ignores an empty name
        ids.append(run_id)
    assert normalized(db, *ids) == rows(db, ids[1])
    assert ml.get_run(ids[1]).info.run_name == "kept"
    for client, run_id in zip((ml, lite), ids, strict=True):
        ml.delete_run(run_id)
        client.log_batch(run_id)  # nothing to log: no look at the (deleted) run, no error


def test_threads_take_turns_on_the_writers_connection(store):
    import threading

    lite, ml, exp, _ = store
    run_id = lite.create_run(exp, run_name="r").info.run_id
    errors = []

    def tag(prefix: str) -> None:
        try:
            for i in range(40):
                lite.set_tag(run_id, f"{prefix}{i}", "v")
                lite.get_run(run_id)
        except Exception as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=tag, args=(p,)) for p in "ab"]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert len([k for k in ml.get_run(run_id).data.tags if k[0] in "ab"]) == 80


# --- reads ------------------------------------------------------------------------------------
FILTERS = [
    "", f"tags.`{vocab.TAG_ROLE}` = '{vocab.ROLE_SWEEP}'",
    f"tags.`{vocab.TAG_ROLE}` = '{vocab.ROLE_POINT}' and attributes.status = 'FINISHED'",
    f"tags.`{vocab.TAG_ROLE}` = '{vocab.ROLE_SWEEP}' and attributes.status = 'RUNNING'",
    f"tags.`{vocab.TAG_RUN_KEY}` = 'k1'", "attributes.end_time >= 1500",
    "attributes.status = 'KILLED'", "tags.`none` = 'x'",
    "metrics.m > 0", "params.p = '1'",  # not read by the lite client: MLflow's answers
]


def test_searches_find_what_mlflows_finds_in_its_order_and_pages(store):
    lite, ml, exp, _ = store
    other = ml.create_experiment("other")
    made = []
    for i, (role, status, start) in enumerate([
            ("sweep", "RUNNING", 1000), ("point", "FINISHED", 1000), ("point", "FINISHED", 1000),
            ("point", "RUNNING", 2000), ("sweep", "FINISHED", 3000), ("point", "KILLED", 500),
            ("point", "FINISHED", 4000)]):
        client = (lite, ml)[i % 2]
        run = client.create_run(exp if i != 6 else other, start_time=start, run_name=f"r{i}",
                                tags={vocab.TAG_ROLE: role, vocab.TAG_RUN_KEY: f"k{i % 3}"})
        metrics, params, _ = entities(client, metrics=[Metric("m", float(i - 2), 1, 0)],
                                      params=[Param("p", str(i % 2))])
        client.log_batch(run.info.run_id, metrics=metrics, params=params)
        if status != "RUNNING":
            client.set_terminated(run.info.run_id, status, end_time=start + 1000)
        made.append(run.info.run_id)
    ml.delete_run(made[2])
    for flt in FILTERS:
        for order in (None, ["attributes.start_time ASC"], ["attributes.start_time DESC"]):
            theirs = ml.search_runs([exp, other], flt, order_by=order)
            ours = lite.search_runs([exp, other], flt, order_by=order)
            assert [r.info.run_id for r in ours] == [r.info.run_id for r in theirs], (flt, order)
            assert all(same_run(a, b) for a, b in zip(ours, theirs, strict=True))
            paged, token = [], None
            while True:
                page = lite.search_runs([exp, other], flt, max_results=2, order_by=order,
                                        page_token=token)
                paged += [r.info.run_id for r in page]
                token = page.token
                if not token:
                    break
            assert paged == [r.info.run_id for r in theirs], ("pages", flt, order)
    ids = ", ".join(f"'{r}'" for r in made[1:5])
    assert [r.info.run_id for r in lite.search_runs([exp], f"attributes.run_id IN ({ids})")] == \
        [r.info.run_id for r in ml.search_runs([exp], f"attributes.run_id IN ({ids})")]


def test_artifacts_are_listed_and_downloaded_as_mlflow_does(store, tmp_path):
    lite, ml, exp, _ = store
    extra = tmp_path / "fig2.png"
    extra.write_bytes(b"png")
    run_id = write_a_parent(lite, exp, TABLE, extra)
    for path in (None, "table1", "sub", "missing"):
        assert [(f.path, f.is_dir, f.file_size) for f in lite.list_artifacts(run_id, path)] == \
            [(f.path, f.is_dir, f.file_size) for f in ml.list_artifacts(run_id, path)], path
    for path in ("config.yaml", "sub/runs.yaml", "table1/fig2.png"):
        a = ml.download_artifacts(run_id, path, str(tmp_path / "a"))
        b = lite.download_artifacts(run_id, path, str(tmp_path / "b"))
        assert os.path.relpath(a, tmp_path / "a") == os.path.relpath(b, tmp_path / "b")
        assert open(a, "rb").read() == open(b, "rb").read(), path
    assert either(lambda: ml.download_artifacts(run_id, "missing.txt", str(tmp_path / "c")))[0] \
        == either(lambda: lite.download_artifacts(run_id, "missing.txt", str(tmp_path / "d")))[0] \
        == "RESOURCE_DOES_NOT_EXIST"
    # stricter than MLflow's local store, which hands out the store itself
    assert either(lambda: lite.download_artifacts(run_id, "../../../mlflow.db",
                                                  str(tmp_path / "d")))[0] == \
        "INVALID_PARAMETER_VALUE", "a path outside the run's artifacts is refused"


def test_a_sweeps_report_reads_the_same_through_either_client(store, tmp_path):
    """The report's reads (jobs.report.results) give the same records either way."""
    from jobs.report import results

    lite, ml, exp, _ = store
    sweep = load_sweep([*SMOKE, f"tracking.store_dir={tmp_path / 'runs'}"])
    tracker = tracking.Tracker(sweep.tracking)
    tracker.ensure_experiment()
    parent = tracker.start_parent(name="p", tags={vocab.TAG_PRESET: "smoke"}, params={},
                                  artifacts={vocab.A_CONFIG: "report: true\n"})
    for spec in sweep.specs[:3]:
        run_id = tracker.start_child(spec, parent, {})
        tracker.finish_child(run_id, spec, {"result": {
            "final_performance": 1.5, "total_performance": -2.0, "cpu_time_s": 0.25,
            "updates_per_step": 13.0, "goals": 7, "curve": [1.0, 2.0], "cpu_curve": [0.1, 0.2],
            "block_ends": [1000, 2000]}, "optimum": 3.0, "shortest_path": 11,
            "worker": {"host": "h", "pid": 1}}, 1)
    tracker.end_parent(parent, "FINISHED", {"wall_time_s": 1.0})
    read = {}
    for name, client in (("theirs", MlflowClient(tracking_uri=tracker.uri)),
                         ("ours", LiteClient(tracker.uri))):
        found = results.find_sweep(client, tracker.uri, sweep.tracking.experiment, parent)
        points = results.with_curves(client, results.gather(client, found)[0])
        read[name] = (found, [(p.run_id, p.metrics, p.params, {k: (list(s), list(v)) for k, (s, v)
                                                                 in p.curves.items()})
                              for p in points])
    assert read["theirs"] == read["ours"]


# --- where it is used ---------------------------------------------------------------------------
def test_it_is_used_only_where_it_writes_what_mlflow_writes(store, tmp_path, monkeypatch):
    lite, _, _, db = store
    uri = lite.tracking_uri
    assert isinstance(liteclient.client_for(uri), LiteClient)
    assert not liteclient.usable("http://127.0.0.1:5000")
    assert not liteclient.usable(vocab.sqlite_uri(tmp_path / "none.db"))
    for name, value in ((liteclient.OFF, "mlflow"), ("MLFLOW_ENABLE_WORKSPACES", "true"),
                        ("_MLFLOW_SERVER_ARTIFACT_ROOT", "s3://bucket")):
        with monkeypatch.context() as m:
            m.setenv(name, value)
            assert not liteclient.usable(uri), f"{name}={value}"
            assert isinstance(liteclient.client_for(uri), MlflowClient)
    con = sqlite3.connect(db)
    with con:
        con.execute("UPDATE alembic_version SET version_num = 'older'")
    con.close()
    assert not liteclient.usable(uri), "a store of another schema is MLflow's to open"


def test_what_it_does_not_do_is_mlflows(store):
    lite, ml, exp, _ = store
    run_id = lite.create_run(exp, run_name="r").info.run_id
    lite.log_batch(run_id, metrics=[Metric("m", 1.0, 5, 0), Metric("m", 2.0, 6, 1)])
    assert [(m.value, m.step) for m in lite.get_metric_history(run_id, "m")] == \
        [(m.value, m.step) for m in ml.get_metric_history(run_id, "m")] == [(1.0, 0), (2.0, 1)]
    unnamed = lite.create_run(exp)  # MLflow makes up the name
    assert unnamed.info.run_name and ml.get_run(unnamed.info.run_id).info.run_name
    lite.delete_run(run_id)
    assert ml.get_run(run_id).info.lifecycle_stage == "deleted"


def test_mlflows_entities_reach_mlflows_client_only():
    ml = MlflowClient(tracking_uri="sqlite:///:memory:")
    metrics, params, tags = liteclient.entities(
        ml, [Metric("m", 1.0, 2, 3)], [Param("p", "v")], [RunTag("t", "v")])
    assert isinstance(metrics[0], MlflowMetric) and isinstance(params[0], MlflowParam) and \
        isinstance(tags[0], MlflowTag)
    assert (metrics[0].key, metrics[0].value, metrics[0].timestamp, metrics[0].step) == \
        ("m", 1.0, 2, 3)


def test_a_default_sweep_never_imports_mlflow(tmp_path):
    """The point of the lite client: with a store template for the installed MLflow (the
    machine's first sweep made it), `python -m jobs.sweep`, its report included, runs
    without importing MLflow (3.1 CPU-s on its critical path)."""
    tracking._create_sqlite_store(tmp_path / "first" / "mlflow.db")  # the template, if none
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "jobs.sweep",
                           "experiment=smoke"], cwd=tmp_path, env=subprocess_env(),
                          capture_output=True, text=True, timeout=600)  # its own imports
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "logged to parent run" in proc.stdout, proc.stdout[-2000:]
    imported = sorted({m[1] for m in re.finditer(r"\|\s+(mlflow[\w.]*)\s*$", proc.stderr,
                                                 re.MULTILINE)})
    assert not imported, f"the sweep imported MLflow: {imported[:10]}"
    assert re.search(r"\|\s+jobs\.run\.liteclient\s*$", proc.stderr, re.MULTILINE), \
        "the import log does not show the sweep's imports at all"
    client = MlflowClient(tracking_uri=vocab.local_store_uri(tmp_path / "qlambda-runs"))
    exp = client.get_experiment_by_name(vocab.DEFAULT_EXPERIMENT)
    runs = client.search_runs([exp.experiment_id], f"tags.`{vocab.TAG_ROLE}` = 'point'")
    assert len(runs) == 6 and {r.info.status for r in runs} == {"FINISHED"}
    parent = client.search_runs([exp.experiment_id], f"tags.`{vocab.TAG_ROLE}` = 'sweep'")[0]
    assert vocab.TAG_CLAIMS in parent.data.tags and json.loads(
        parent.data.tags[liteclient.LOGGED_ARTIFACTS_TAG]) == [
        {"path": "table1/table1.json", "type": "table"}]
    assert client.load_table(exp.experiment_id, "table1/table1.json").shape[0] == 3
