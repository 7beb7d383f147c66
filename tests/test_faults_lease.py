"""Two drivers, one grid: started at the same moment on the same store (a cron job and a
user, two nightly triggers), they share the points through their leases instead of each
running all of them, and the store ends with exactly one FINISHED run per grid point."""

from __future__ import annotations

import pytest
from conftest import SMOKE, assert_store_holds_grid, runs_in, start_cli

from jobs import vocab
from jobs.run.config import load_sweep
from jobs.run.tracking import Tracker

pytestmark = pytest.mark.slow  # a long end-to-end module: first in the queue (conftest.py)

# 12 runs of 2M steps on one worker per driver: both are still busy when the other starts
GRID = [*SMOKE, "seeds=[0,1]", "run.steps=2000000", "run.monitor_every=100000",
        "run.final_window=10000", "cluster.num_cpus=1"]


def test_two_drivers_on_one_grid_leave_one_finished_run_per_point(tmp_path):
    store = tmp_path / "qlambda-runs"
    args = [*GRID, f"tracking.store_dir={store}"]
    uri = f"sqlite:///{store / 'mlflow.db'}"
    sweep = load_sweep(args)
    # a fresh SQLite store created by two processes at once races in its migrations: the
    # store exists before the drivers start, as it does after any first sweep
    Tracker(sweep.tracking).ensure_experiment()
    drivers = [start_cli(args, cwd=tmp_path) for _ in range(2)]
    outputs = [d.communicate(timeout=600) for d in drivers]
    for driver, (out, err) in zip(drivers, outputs, strict=True):
        assert driver.returncode == 0, f"both drivers succeed: {out}\n{err}"
    assert_store_holds_grid(uri, sweep.specs)
    parents = runs_in(uri, role=vocab.ROLE_SWEEP)
    assert [p.info.status for p in parents] == ["FINISHED", "FINISHED"], "two sweeps, both done"
    ran = [int(p.data.metrics["runs_finished"]) for p in parents]
    assert sum(ran) == len(sweep.specs), f"each point was run by one driver only: {ran}"
    for p in parents:
        accounted = sum(int(p.data.metrics[m]) for m in
                        ("runs_finished", "runs_skipped", "runs_elsewhere"))
        assert accounted == len(sweep.specs), f"a driver accounts for every point: {p.data}"
    assert all(ran) or any(p.data.metrics["runs_elsewhere"] for p in parents), \
        f"the drivers overlapped (else this test proves nothing): {ran}"
