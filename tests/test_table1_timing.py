"""CPU times that are comparable: jobs.table1 uses only runs timed by the sweep's code on its
host for the CPU columns and claims 1-4, lists the others, and re-times them, checked, with
rerun_timings.

The store is written here with MlflowClient, as jobs.sweep writes it: a sweep (this
checkout's code version) of 5 small mazes x Q-learning, Fast Q(0.9), PW Q(0.9) that reused
its Q-learning runs from an older sweep of other code (listed in its runs.json), with its
resolved config recorded as config.yaml, so the report can rebuild each run's spec.
"""

from __future__ import annotations

import csv
import io
import json
import socket
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mlflow import MlflowClient
from mlflow.entities import Metric, Param
from test_table1 import fake_counts

import qlambda
from jobs import vocab
from jobs.provenance import code_version
from jobs.report import table1
from jobs.run.config import load_sweep
from jobs.vocab import TAG_WORKER

pytestmark = pytest.mark.slow  # a long end-to-end module: first in the queue (conftest.py)

OVERRIDES = ["experiment=smoke", "maze.count=5", "maze.size=8", "run.steps=3000",
             "run.monitor_every=500", "run.final_window=500"]
OLD_CODE = "0.0.1+gold"
HOST = socket.gethostname()


def start_parent(client, exp, code, config=None, name="sweep") -> str:
    tags = {vocab.TAG_ROLE: vocab.ROLE_SWEEP, vocab.TAG_PRESET: "smoke",
            vocab.TAG_SWEEP_ID: name, vocab.TAG_CODE_VERSION: code,
            vocab.TAG_RESULTS_VERSION: str(qlambda.RESULTS_VERSION), "qlambda.host": HOST}
    run_id = client.create_run(exp, tags=tags, run_name=name).info.run_id
    if config is not None:
        client.log_text(run_id, yaml.safe_dump(config), vocab.A_CONFIG)
    return run_id


def record(client, exp, parent, spec, code, host=HOST, total_offset=0.0) -> str:
    """One FINISHED child run of ``spec`` as the sweep records it (key, worker, metrics)."""
    maze = qlambda.generate_maze(**spec.maze_kwargs())
    result = qlambda.run_one(maze, **spec.run_kwargs())
    tags = {vocab.TAG_PARENT: parent, vocab.TAG_ROLE: vocab.ROLE_POINT,
            vocab.TAG_RUN_KEY: spec.key, vocab.TAG_SYSTEM: spec.system,
            vocab.TAG_CODE_VERSION: code, TAG_WORKER: f"{host}:4242",
            vocab.TAG_RESULTS_VERSION: str(qlambda.RESULTS_VERSION)}
    run_id = client.create_run(exp, tags=tags).info.run_id
    params = {"algorithm": spec.algorithm, "lam": spec.lam, "beta": spec.beta,
              "maze_index": spec.maze_index, "seed": spec.seed, "steps": spec.steps}
    now = int(time.time() * 1000)
    scalars = {vocab.M_FINAL: result.final_performance,
               vocab.M_TOTAL: result.total_performance + total_offset,
               vocab.M_CPU: result.cpu_time_s, vocab.M_OPTIMUM: maze.optimum(window=500),
               vocab.M_UPDATES_PER_STEP: result.updates_per_step}
    metrics = [Metric(k, float(v), now, 0) for k, v in scalars.items()]
    metrics += [Metric(vocab.C_CPU, float(v), now, int(s)) for s, v in
                zip(result.block_ends, np.cumsum(result.cpu_curve), strict=True)]
    client.log_batch(run_id, metrics=metrics,
                     params=[Param(k, str(v)) for k, v in params.items()])
    client.set_terminated(run_id, "FINISHED")
    return run_id


def make_store(root: Path, *, rerun_timings=False, code=None, q_host=HOST, tamper=False):
    """A store whose sweep reused its 5 Q-learning runs from a sweep of OLD_CODE."""
    uri = f"sqlite:///{root / 'mlflow.db'}"
    client = MlflowClient(tracking_uri=uri)
    exp = client.create_experiment(vocab.DEFAULT_EXPERIMENT,
                                   artifact_location=(root / "artifacts").as_uri())
    grid = load_sweep(OVERRIDES + [f"rerun_timings={str(rerun_timings).lower()}"])
    old = start_parent(client, exp, OLD_CODE, name="old")
    parent = start_parent(client, exp, code or code_version(), grid.config)
    listing = []
    for i, spec in enumerate(grid.specs):
        if spec.algorithm == "q":
            run_id = record(client, exp, old, spec, OLD_CODE, host=q_host,
                            total_offset=1.0 if tamper and i == 0 else 0.0)
            listing.append({"key": spec.key, "system": spec.system, "beta": spec.beta,
                            "maze_index": spec.maze_index, "seed": spec.seed,
                            "run_id": run_id, "status": "FINISHED", "skipped": True})
        else:
            run_id = record(client, exp, parent, spec, code or code_version())
            listing.append({"key": spec.key, "system": spec.system, "beta": spec.beta,
                            "maze_index": spec.maze_index, "seed": spec.seed,
                            "run_id": run_id, "status": "FINISHED"})
    client.log_dict(parent, {"sweep_id": "sweep", "runs": listing}, vocab.A_RUNS)
    for run in (old, parent):
        client.set_terminated(run, "FINISHED")
    return uri, client, parent


def read_csv(path: Path) -> dict[str, dict[str, str]]:
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    return {row["system"]: row for row in csv.DictReader(io.StringIO("\n".join(lines)))}


def report(uri, parent, out, **kwargs):
    return table1.report_for_sweep(uri, None, parent, out_dir=out, counts=fake_counts(),
                                   echo=False, **kwargs)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    return make_store(tmp_path_factory.mktemp("timing"))


def test_reused_runs_of_other_code_are_left_out_of_every_cpu_figure(store, tmp_path):
    uri, _, parent = store
    built = report(uri, parent, tmp_path, log=False, rerun_timings=False)
    table = read_csv(built.files["table1.csv"])
    assert table["Q-learning"]["n_runs"] == "5", "the learning figures keep the reused runs"
    assert table["Q-learning"]["cpu_n"] == "0" and table["Q-learning"]["cpu_mean"] == "", (
        f"stale CPU times in the table: {table['Q-learning']}")
    assert table["Fast Q(0.9)"]["cpu_n"] == "5" and table["Fast Q(0.9)"]["cpu_ratio_q"] == ""
    claim4 = built.claims[3]
    assert claim4.verdict == "INCONCLUSIVE" and "only 0 maze(s)" in claim4.evidence
    timing = json.loads(built.files["claims.json"].read_text())["timing"]
    assert len(timing["left_out"]) == 5 and timing["code_version"] == code_version()
    assert all(OLD_CODE in line for line in timing["left_out"])
    md = built.files["table1.md"].read_text()
    assert "5 run(s) in the table were timed otherwise" in md and "rerun_timings=true" in md
    html = built.files["report.html"].read_text()
    assert "CPU times left out" in html and f"timed by code version {OLD_CODE}" in html


def test_rerun_timings_re_times_them_once_and_checks_they_learn_the_same(tmp_path,
                                                                        monkeypatch):
    uri, client, parent = make_store(tmp_path / "store")
    built = report(uri, parent, tmp_path / "first", rerun_timings=True)
    assert len(built.retimed) == 5 and "5 run(s) re-timed here" in " ".join(built.retime_notes)
    table = read_csv(built.files["table1.csv"])
    assert table["Q-learning"]["cpu_n"] == "5" and float(table["Q-learning"]["cpu_mean"]) > 0
    assert table["Fast Q(0.9)"]["cpu_ratio_q"] != "", "the paired CPU/Q ratio is back"
    assert built.selection.timed_elsewhere == []
    logged = {f.path for f in client.list_artifacts(parent, vocab.A_REPORT_DIR)}
    assert f"{vocab.A_REPORT_DIR}/{vocab.A_RETIMED}" in logged

    def no_runs(*args, **kwargs):
        raise AssertionError("a logged re-timing was re-run")

    monkeypatch.setattr(qlambda, "run_one", no_runs)
    again = report(uri, parent, tmp_path / "again", log=False, rerun_timings=True)
    assert read_csv(again.files["table1.csv"])["Q-learning"]["cpu_n"] == "5"


def test_the_sweeps_config_asks_for_the_re_timing(tmp_path):
    uri, _, parent = make_store(tmp_path / "store", rerun_timings=True)
    built = report(uri, parent, tmp_path / "out", log=False)
    assert len(built.retimed) == 5, built.retime_notes


def test_a_re_run_that_learns_differently_is_not_used(tmp_path):
    uri, _, parent = make_store(tmp_path / "store", tamper=True)
    built = report(uri, parent, tmp_path / "out", log=False, rerun_timings=True)
    assert len(built.retimed) == 4
    assert "the re-run learns differently" in " ".join(built.retime_notes)
    assert len(built.selection.timed_elsewhere) == 1


def test_runs_timed_on_another_host_are_left_out(tmp_path):
    uri, _, parent = make_store(tmp_path / "store", code=OLD_CODE, q_host="elsewhere")
    built = report(uri, parent, tmp_path / "out", log=False, rerun_timings=False)
    reasons = {e.reason for e in built.selection.timed_elsewhere}
    assert reasons and all(r.startswith("timed on host elsewhere") for r in reasons), reasons
    assert read_csv(built.files["table1.csv"])["Fast Q(0.9)"]["cpu_n"] == "5"


def test_re_timing_needs_the_sweeps_code_version(tmp_path):
    uri, _, parent = make_store(tmp_path / "store", code="9.9.9+gnewer")
    built = report(uri, parent, tmp_path / "out", log=False, rerun_timings=True)
    assert built.retimed == {} and "nothing re-timed: this process is code version" in \
        " ".join(built.retime_notes)


def test_the_95_intervals_are_in_the_csv_the_json_the_html_and_the_parent_run(store, tmp_path):
    uri, client, parent = store
    built = report(uri, parent, tmp_path, rerun_timings=False)
    table = read_csv(built.files["table1.csv"])
    for system, row in table.items():
        for column in ("final", "total"):
            low, mean, high = (float(row[f"{column}_{k}"]) for k in ("low", "mean", "high"))
            assert low <= mean <= high, f"{system} {column}: {low} {mean} {high}"
        assert float(row["total_low"]) < float(row["total_high"]), f"{system}: a zero-width total"
    fast = table["Fast Q(0.9)"]
    assert float(fast["fast_pw_total_ratio_low"]) <= float(fast["fast_pw_total_ratio"]) <= \
        float(fast["fast_pw_total_ratio_high"])
    assert table["PW Q(0.9)"]["pw_fast_cpu_ratio_low"] != ""
    data = json.loads(built.files["claims.json"].read_text())
    assert data["confidence"] == 0.95 and len(data["table"]) == 3
    assert {"statistic", "low", "high", "interval", "parts"} <= set(data["claims"][5])
    html = built.files["report.html"].read_text()
    assert "95% bootstrap interval of the mean" in html and "Statistic" in html
    run = client.get_run(parent)
    for c in built.claims:
        assert run.data.tags[f"{vocab.TAG_CLAIM}{c.number}"].startswith(c.verdict)
        if c.headline != "–":
            assert run.data.metrics[f"claim_{c.number}_low"] == c.low
    local = client.download_artifacts(parent, vocab.A_TABLE, tmp_path)
    logged = json.loads(Path(local).read_text())
    assert "total_low" in logged["columns"] and "cpu_ratio_q_high" in logged["columns"]
