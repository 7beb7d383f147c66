"""The real thing: ``python -m jobs.sweep experiment=smoke`` reports Table 1 at its end, and
the table matches numbers computed here from the child runs' metrics in the store.

A second invocation skips every point (their FINISHED runs are reused) and must report the
same table from the runs it reused.
"""

from __future__ import annotations

import csv
import io
import math
import os
import statistics
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest
from mlflow import MlflowClient

from jobs import vocab

pytestmark = pytest.mark.slow  # a long end-to-end module: first in the queue (conftest.py)

REPO = Path(__file__).resolve().parent.parent
SMOKE_ROWS = ["Q-learning", "Fast Q(0.9)", "PW Q(0.9)"]  # conf/systems/smoke.yaml
SMOKE_RUNS = 6  # 2 small mazes x 3 systems x seed 0


def sweep(store: Path, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("RAY_ADDRESS", None)
    env.pop("MLFLOW_TRACKING_URI", None)
    return subprocess.run(
        [sys.executable, "-m", "jobs.sweep", "experiment=smoke", f"tracking.store_dir={store}",
         "cluster.num_cpus=1"], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def sweeps_in(client: MlflowClient) -> list:
    exp = client.get_experiment_by_name(vocab.DEFAULT_EXPERIMENT)
    return client.search_runs([exp.experiment_id],
                              f"tags.`{vocab.TAG_ROLE}` = '{vocab.ROLE_SWEEP}'",
                              order_by=["attributes.start_time ASC"])


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    root = tmp_path_factory.mktemp("smoke")
    store = root / "qlambda-runs"
    first = sweep(store, root)
    assert first.returncode == 0, f"the smoke sweep failed:\n{first.stdout}\n{first.stderr}"
    second = sweep(store, root)
    assert second.returncode == 0, f"the resumed sweep failed:\n{second.stderr}"
    client = MlflowClient(tracking_uri=f"sqlite:///{store / 'mlflow.db'}")
    parents = sweeps_in(client)
    assert len(parents) == 2, f"two invocations, two parent runs: {len(parents)}"
    return dict(root=root, store=store, client=client, first=first, second=second,
                parents=[p.info.run_id for p in parents])


def expected_from_metrics(client, parent_id) -> dict[str, dict[str, list[float]]]:
    """Per system, each metric over the first sweep's FINISHED child runs, read here."""
    exp = client.get_experiment_by_name(vocab.DEFAULT_EXPERIMENT)
    children = client.search_runs([exp.experiment_id],
                                  f"tags.`{vocab.TAG_PARENT}` = '{parent_id}'")
    by_system: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for run in children:
        assert run.info.status == "FINISHED", run.info
        for metric in (vocab.M_FINAL, vocab.M_TOTAL, vocab.M_CPU):
            by_system[run.data.tags[vocab.TAG_SYSTEM]][metric].append(run.data.metrics[metric])
    return by_system


def read_table(path: Path) -> dict[str, dict[str, str]]:
    lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    return {row["system"]: row for row in csv.DictReader(io.StringIO("\n".join(lines)))}


def check_table(table, expected):
    assert list(table) == SMOKE_ROWS, f"rows: {list(table)}"
    for system, metrics in expected.items():
        assert int(table[system]["n_runs"]) == len(metrics[vocab.M_FINAL]) == 2, system
        for column, metric in (("final", vocab.M_FINAL), ("total", vocab.M_TOTAL),
                               ("cpu", vocab.M_CPU)):
            values = metrics[metric]
            for stat, want in (("mean", statistics.fmean(values)),
                               ("std", statistics.stdev(values))):
                got = float(table[system][f"{column}_{stat}"])
                assert math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12), (
                    f"{system} {column} {stat}: table {got}, runs {want}")


def test_the_sweep_prints_the_table_at_its_end(smoke):
    out = smoke["first"].stdout
    assert f"Complete sweep: all {SMOKE_RUNS} grid points" in out, out
    for system in SMOKE_ROWS:
        assert system in out, f"{system} missing from the printed table"
    assert "claim 7:" in out


def test_table_matches_the_child_runs_metrics(smoke):
    first = smoke["parents"][0]
    report_dir = smoke["store"] / "reports" / first
    check_table(read_table(report_dir / "table1.csv"), expected_from_metrics(smoke["client"],
                                                                             first))


def test_every_artifact_is_logged_to_the_parent_run(smoke, tmp_path):
    client, first = smoke["client"], smoke["parents"][0]
    logged = {f.path: f.file_size for f in client.list_artifacts(first, vocab.A_REPORT_DIR)}
    for name in ("table1.md", "table1.csv", "table1.tex", "table1.json", "claims.json",
                 "claims.md", "readme.md", "report.html", "fig4a.png", "fig4b.png", "fig2.png",
                 "cpu_by_lambda.png", "perf_by_lambda.png"):
        assert logged.get(f"{vocab.A_REPORT_DIR}/{name}", 0) > 0, f"{name}: {sorted(logged)}"
    local = client.download_artifacts(first, f"{vocab.A_REPORT_DIR}/table1.csv", tmp_path)
    check_table(read_table(Path(local)), expected_from_metrics(client, first))
    assert client.get_run(first).data.tags.get(vocab.TAG_CLAIMS), "no verdicts tag"


def test_a_resumed_sweep_reports_the_same_table_from_reused_runs(smoke):
    first, second = smoke["parents"]
    assert f"{SMOKE_RUNS} skipped" in smoke["second"].stdout, smoke["second"].stdout
    table = read_table(smoke["store"] / "reports" / second / "table1.csv")
    check_table(table, expected_from_metrics(smoke["client"], first))
    md = (smoke["store"] / "reports" / second / "table1.md").read_text()
    assert "PARTIAL" not in md, "reused runs are the sweep's own points, not left out"
