"""The same sweep, through the real command line, against a real `mlflow server` (started by
the test on 127.0.0.1) and joined to a real `ray start --head` cluster via cluster.address:
the same runs, keys and results as the local default."""

from __future__ import annotations

import pytest
from conftest import SMOKE, run_cli, runs_in

from jobs import vocab
from jobs.run.config import load_sweep

pytestmark = pytest.mark.slow  # a long end-to-end module: first in the queue (conftest.py)

DETERMINISTIC = (vocab.M_FINAL, vocab.M_TOTAL, vocab.M_GOALS, vocab.M_UPDATES_PER_STEP,
                 vocab.M_OPTIMUM)


def recorded(uri: str) -> dict[str, dict[str, float]]:
    """run key -> the deterministic metrics of its FINISHED child run."""
    out = {}
    for run in runs_in(uri, role=vocab.ROLE_POINT):
        assert run.info.status == "FINISHED", f"{run.info.run_name} is {run.info.status}"
        key = run.data.tags[vocab.TAG_RUN_KEY]
        assert key not in out, f"run key {key} recorded twice"
        out[key] = {m: run.data.metrics[m] for m in DETERMINISTIC}
    return out


@pytest.fixture(scope="module")
def cluster_sweep(ray_head, tmp_path_factory):
    """The smoke sweep joined to the test's Ray head, into a local SQLite store."""
    cwd = tmp_path_factory.mktemp("cluster-sweep")
    proc = run_cli([*SMOKE, f"cluster.address={ray_head.address}"], cwd=cwd, env=ray_head.env)
    assert proc.returncode == 0, f"the sweep joined to {ray_head.address} failed: {proc.stderr}"
    return cwd, proc


def test_sweep_joins_a_running_cluster_through_cluster_address(cluster_sweep, ray_head):
    cwd, proc = cluster_sweep
    uri = f"sqlite:///{cwd / vocab.DEFAULT_STORE_DIR / 'mlflow.db'}"
    keys = set(load_sweep(SMOKE).keys)
    assert set(recorded(uri)) == keys, "every grid point recorded once"
    parent = runs_in(uri, role=vocab.ROLE_SWEEP)[0]
    assert parent.data.params["cluster_address"] == ray_head.address
    assert parent.data.params["workers"] == str(ray_head.num_cpus), "one actor per cluster CPU"
    assert sorted(p.name for p in cwd.iterdir()) == [vocab.DEFAULT_STORE_DIR], \
        "the default store is the only thing written in the cwd"


def test_sweep_against_a_tracking_server_gives_the_same_runs(cluster_sweep, mlflow_server,
                                                             tmp_path):
    proc = run_cli([*SMOKE, f"tracking.uri={mlflow_server.uri}"], cwd=tmp_path)
    assert proc.returncode == 0, f"the sweep against {mlflow_server.uri} failed: {proc.stderr}"
    assert mlflow_server.uri in proc.stdout
    on_server = recorded(mlflow_server.uri)
    cwd, _ = cluster_sweep
    local = recorded(f"sqlite:///{cwd / vocab.DEFAULT_STORE_DIR / 'mlflow.db'}")
    assert on_server == local, "same keys, bit-identical results, wherever they ran"
    parent = runs_in(mlflow_server.uri, role=vocab.ROLE_SWEEP)[0]
    from mlflow.tracking import MlflowClient

    names = {f.path for f in MlflowClient(mlflow_server.uri).list_artifacts(parent.info.run_id)}
    assert {"config.yaml", "provenance.json"} <= names, "artifacts go through the server"
    assert not (tmp_path / vocab.DEFAULT_STORE_DIR / "mlflow.db").exists(), \
        "with a server no local SQLite store is created"
