"""Bad input to ``python -m jobs.table1``: one line on stderr, exit status 2, no traceback,
and nothing written (no report, no store created where there was none)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mlflow import MlflowClient

from jobs import table1, vocab


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A store with an empty sweep, a sweep whose only run FAILED, and a non-sweep run."""
    root = tmp_path_factory.mktemp("errors")
    uri = f"sqlite:///{root / 'mlflow.db'}"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment(vocab.DEFAULT_EXPERIMENT,
                                   artifact_location=(root / "artifacts").as_uri())
    client.create_experiment("no-sweeps", artifact_location=(root / "other").as_uri())
    sweep_tags = {vocab.TAG_ROLE: vocab.ROLE_SWEEP, vocab.TAG_PRESET: "smoke",
                  vocab.TAG_CODE_VERSION: "v", vocab.TAG_RESULTS_VERSION: "1"}
    empty = client.create_run(exp, tags=sweep_tags).info.run_id
    failed = client.create_run(exp, tags=sweep_tags).info.run_id
    child = client.create_run(exp, tags={
        vocab.TAG_PARENT: failed, vocab.TAG_ROLE: vocab.ROLE_POINT,
        vocab.TAG_SYSTEM: "Q-learning", vocab.TAG_CODE_VERSION: "v",
        vocab.TAG_RESULTS_VERSION: "1"}).info.run_id
    client.set_terminated(child, "FAILED")
    return dict(root=root, uri=uri, empty=empty, failed=failed, child=child)


def one_line_error(capsys, argv) -> str:
    code = table1.main(argv)
    captured = capsys.readouterr()
    assert code == vocab.EXIT_USAGE, f"exit {code} for {argv}: {captured}"
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m jobs.table1: error: "), (
        f"expected one error line, got: {captured.err!r}")
    assert "Traceback" not in captured.err
    return lines[0]


def test_parent_run_that_does_not_exist(store, capsys, tmp_path):
    line = one_line_error(capsys, ["--tracking-uri", store["uri"], "--parent-run", "0" * 32,
                                   "--out", str(tmp_path / "out")])
    assert "no run '" + "0" * 32 in line, line
    assert not (tmp_path / "out").exists(), "a failed report must write nothing"


def test_run_that_is_not_a_sweep(store, capsys):
    line = one_line_error(capsys, ["--tracking-uri", store["uri"], "--parent-run", store["child"]])
    assert "not a sweep's parent run" in line, line


def test_experiment_that_does_not_exist(store, capsys):
    line = one_line_error(capsys, ["--tracking-uri", store["uri"], "--experiment", "nope"])
    assert "no experiment 'nope'" in line and "qlambda" in line, (
        f"the error should name the experiments there are: {line}")


def test_experiment_without_a_sweep(store, capsys):
    line = one_line_error(capsys, ["--tracking-uri", store["uri"], "--experiment", "no-sweeps"])
    assert "has no sweep" in line, line


def test_empty_sweep(store, capsys):
    line = one_line_error(capsys, ["--tracking-uri", store["uri"], "--parent-run", store["empty"]])
    assert "has no runs" in line, line


def test_sweep_whose_runs_all_failed(store, capsys):
    line = one_line_error(capsys, ["--tracking-uri", store["uri"],
                                   "--parent-run", store["failed"]])
    assert "none can go into Table 1" in line and "1 FAILED" in line, line


def test_sqlite_store_that_does_not_exist_is_not_created(capsys, tmp_path):
    db = tmp_path / "nowhere" / "mlflow.db"
    line = one_line_error(capsys, ["--tracking-uri", f"sqlite:///{db}"])
    assert "no MLflow store" in line, line
    assert not db.exists() and not db.parent.exists(), "reading must not create a store"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_tracking_server_fails_fast_from_the_command_line(tmp_path):
    uri = f"http://127.0.0.1:{free_port()}"
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "jobs.table1", "--tracking-uri", uri],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120,
                          env={**os.environ, "MLFLOW_TRACKING_URI": "",
                               "PYTHONPATH": str(Path(__file__).resolve().parent.parent)})
    took = time.monotonic() - started
    assert done.returncode == vocab.EXIT_USAGE, (done.returncode, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot reach MLflow tracking server" in lines[0], done.stderr
    assert took < 60, f"an unreachable server took {took:.0f} s to report"
    assert not (tmp_path / "reports").exists()
