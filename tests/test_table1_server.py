"""jobs.table1 against a real ``mlflow server`` (the cluster/nightly setup): it reads the
sweep over HTTP and logs its files through the server's artifact proxy."""

from __future__ import annotations

import json

from mlflow import MlflowClient
from test_table1 import fake_counts, record_point, start_parent

from jobs import vocab
from jobs.report import table1


def test_report_over_http_is_logged_through_the_artifact_proxy(mlflow_server, tmp_path):
    client = MlflowClient(tracking_uri=mlflow_server.uri)
    exp = client.create_experiment("table1-over-http")
    parent = start_parent(client, exp, expected=2)
    for algorithm, lam, beta in (("q", 0.0, 0.0), ("fast", 0.9, 0.2)):
        record_point(client, exp, parent, algorithm, lam, beta, 0, 0)
    client.set_terminated(parent, "FINISHED")

    report = table1.report_for_sweep(mlflow_server.uri, "table1-over-http", None,
                                     out_dir=tmp_path / "out", counts=fake_counts(), echo=False)
    assert report.sweep.run_id == parent and report.logged
    assert [r.system for r in report.rows] == ["Q-learning", "Fast Q(0.9)"]
    logged = {f.path: f.file_size for f in client.list_artifacts(parent, vocab.A_REPORT_DIR)}
    for name in ("report.html", "table1.csv", "table1.json", "fig4a.png", "readme.md"):
        assert logged.get(f"{vocab.A_REPORT_DIR}/{name}", 0) > 0, f"{name}: {sorted(logged)}"
    tags = client.get_run(parent).data.tags
    assert {"path": vocab.A_TABLE, "type": "table"} in json.loads(
        tags["mlflow.loggedArtifacts"])
    assert tags[vocab.TAG_CLAIMS].endswith("N/A")
