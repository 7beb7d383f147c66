"""A fresh SQLite store copied from the template (jobs/run/store_template.py) holds what one
that MLflow migrated holds, opens like one, and a broken template never breaks a store."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from jobs import vocab
from jobs.run import store_template, tracking

# columns that differ between any two stores: when their Default experiment was made
TIMES = {"creation_time", "last_update_time"}


@pytest.fixture()
def cache(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("QLAMBDA_STORE_CACHE", str(folder))
    return folder


def contents(path: Path) -> dict:
    """Every table's schema and rows (time columns left out), and the journal mode."""
    con = sqlite3.connect(path)
    try:
        out = {"journal_mode": con.execute("PRAGMA journal_mode").fetchone()[0]}
        for name, sql in con.execute(
                "SELECT name, sql FROM sqlite_master WHERE sql IS NOT NULL ORDER BY name"):
            out[f"schema {name}"] = sql
        for (table,) in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'"):
            cursor = con.execute(f'SELECT * FROM "{table}"')
            keep = [i for i, d in enumerate(cursor.description) if d[0] not in TIMES]
            out[f"rows {table}"] = sorted(tuple(row[i] for i in keep) for row in cursor)
        return out
    finally:
        con.close()


def make(path: Path) -> Path:
    tracking._create_sqlite_store(path)
    return path


def test_the_first_store_is_migrated_and_kept_as_the_template(tmp_path, cache):
    assert not store_template.template_path().exists()
    make(tmp_path / "a" / "mlflow.db")
    template = store_template.template_path()
    assert template.parent == cache and template.is_file(), "no template was kept"
    kept = contents(template)
    assert kept["rows experiments"] == [], \
        f"the template must not hold the Default experiment (its path is the store's): " \
        f"{kept['rows experiments']}"
    assert kept["journal_mode"] == "delete", "the template's journal mode is set per copy"
    assert not list(cache.glob("*.part")), "a partial template was left behind"


def test_a_store_from_the_template_holds_what_a_migrated_one_holds(tmp_path, cache):
    migrated = make(tmp_path / "a" / "mlflow.db")
    template = store_template.template_path()
    stamp = template.stat().st_mtime_ns
    copied = make(tmp_path / "b" / "mlflow.db")
    assert template.stat().st_mtime_ns == stamp, "the second store must copy the template"
    a, b = contents(migrated), contents(copied)
    differ = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
    assert not differ, f"the two stores differ in {differ}"  # the Default experiment too
    assert a["journal_mode"] == "wal", "a new store is in WAL mode from the start"


@pytest.mark.parametrize("setting", [("_MLFLOW_SERVER_ARTIFACT_ROOT", "/srv/artifacts"),
                                     ("QLAMBDA_STORE_CLIENT", "mlflow")])
def test_a_copy_is_finished_by_mlflow_where_its_settings_change_the_store(
        tmp_path, cache, monkeypatch, setting):
    """A server's artifact root moves the Default experiment's artifacts: the lite client
    does not know where, so MLflow itself finishes the copy (and opens the store after)."""
    monkeypatch.setenv(*setting)
    migrated = make(tmp_path / "a" / "mlflow.db")
    copied = make(tmp_path / "b" / "mlflow.db")
    assert contents(migrated)["rows experiments"] == contents(copied)["rows experiments"]


def test_a_store_from_the_template_works_like_any_other(tmp_path, cache):
    make(tmp_path / "a" / "mlflow.db")
    path = make(tmp_path / "b" / "mlflow.db")
    client = MlflowClient(tracking_uri=vocab.sqlite_uri(path))
    default = client.get_experiment("0")
    assert default.name == "Default" and default.lifecycle_stage == "active"
    exp = client.create_experiment("qlambda")
    assert exp == "1", f"the first experiment of a new store is 1, got {exp}"
    run = client.create_run(exp)
    client.log_metric(run.info.run_id, "final", 41.5)
    client.set_terminated(run.info.run_id)
    assert client.get_run(run.info.run_id).data.metrics == {"final": 41.5}


@pytest.mark.parametrize("broken", [b"not a database", b""])
def test_a_broken_template_is_replaced_and_the_store_made_anyway(tmp_path, cache, broken):
    template = store_template.template_path()
    template.parent.mkdir(parents=True)
    template.write_bytes(broken)
    path = make(tmp_path / "a" / "mlflow.db")
    assert MlflowClient(tracking_uri=vocab.sqlite_uri(path)).get_experiment("0").name == "Default"
    assert contents(template)["rows experiments"] == [], "the broken template was not replaced"
    assert not list(path.parent.glob("*.new*")), "the half-made store was left behind"


def test_a_cache_that_cannot_be_written_only_costs_the_template(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache folder would be")
    monkeypatch.setenv("QLAMBDA_STORE_CACHE", str(blocked / "cache"))
    path = make(tmp_path / "a" / "mlflow.db")
    assert MlflowClient(tracking_uri=vocab.sqlite_uri(path)).get_experiment("0").name == "Default"


def test_another_version_has_another_template(monkeypatch, cache):
    here = store_template.template_path()
    monkeypatch.setattr(store_template, "_version", lambda name: "9.9")
    assert store_template.template_path() != here and \
        store_template.template_path().parent == here.parent


def test_a_template_from_another_schema_is_replaced(tmp_path, cache):
    """One that looks migrated but that MLflow refuses to open (another schema version)."""
    make(tmp_path / "a" / "mlflow.db")
    template = store_template.template_path()
    con = sqlite3.connect(template)
    with con:
        con.execute("UPDATE alembic_version SET version_num = 'not-a-revision'")
    con.close()
    path = make(tmp_path / "b" / "mlflow.db")
    assert MlflowClient(tracking_uri=vocab.sqlite_uri(path)).get_experiment("0").name == "Default"
    con = sqlite3.connect(template)
    try:
        kept = con.execute("SELECT version_num FROM alembic_version").fetchall()
    finally:
        con.close()
    assert kept != [("not-a-revision",)], "the refused template was not replaced"
