"""The tracking server goes away mid-sweep, for real: `mlflow server` is stopped by its PID
and started again on the same store. Results that arrive meanwhile wait (the driver retries
with backoff; each is in the local spool first) and land when the server is back. A server
that never returns within tracking.retry_timeout_s aborts the sweep, non-zero, naming the
spool that holds the unsent results, and the next invocation delivers them."""

from __future__ import annotations

import threading
import time

import pytest
from conftest import SMOKE, assert_store_holds_grid, runs_in, wait_for
from fault_workers import FaultyWorker, set_faults

from jobs import sweep as sweep_mod
from jobs import vocab
from jobs.cli import cli_errors
from jobs.run import sweep as driver
from jobs.run.config import load_sweep
from jobs.vocab import EXIT_ABORTED

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("ray_local")]
GRID = [*SMOKE, "seeds=[0,1]"]  # 12 short runs, stretched to ~0.4 s each by delay_s


def finished(uri: str, experiment: str) -> int:
    return sum(r.info.status == "FINISHED" for r in runs_in(uri, experiment, vocab.ROLE_POINT))


def stop_after_first_result(server, experiment: str, outage_s: float | None, seen: dict):
    """In the background: once a run is recorded, stop the server; restart it on the same
    store after ``outage_s`` (None: never)."""
    def act():
        wait_for(lambda: finished(server.uri, experiment) >= 1, 120, "the first recorded run")
        seen["finished_before"] = finished(server.uri, experiment)
        started = time.monotonic()
        server.stop()
        if outage_s is not None:
            time.sleep(outage_s)
            server.start()
            seen["outage_s"] = time.monotonic() - started

    thread = threading.Thread(target=act, daemon=True)
    thread.start()
    return thread


def test_server_outage_mid_sweep_loses_nothing(mlflow_server, tmp_path):
    sweep = load_sweep([*GRID, f"tracking.uri={mlflow_server.uri}",
                                  "tracking.experiment=outage",
                                  f"tracking.store_dir={tmp_path / 'store'}"])
    set_faults(delay_s=0.4)
    seen: dict = {}
    thread = stop_after_first_result(mlflow_server, "outage", 10.0, seen)
    assert driver.run_sweep(sweep, worker_cls=FaultyWorker) == 0, "the sweep completes"
    thread.join(180)
    assert seen.get("outage_s", 0) >= 10, f"the server was down for 10 s or more: {seen}"
    assert seen["finished_before"] < len(sweep.specs), "the outage hit the middle of the sweep"
    assert_store_holds_grid(mlflow_server.uri, sweep.specs, "outage")
    parent = runs_in(mlflow_server.uri, "outage", vocab.ROLE_SWEEP)[0]
    assert parent.info.status == "FINISHED"
    assert parent.data.metrics["tracking_write_s"] >= 5, "the writes waited out the outage"
    assert not list((tmp_path / "store" / "spool").glob("*.jsonl")), "nothing left unsent"


def test_server_that_never_returns_aborts_and_the_next_sweep_delivers(mlflow_server, tmp_path,
                                                                      capsys):
    args = [*GRID, f"tracking.uri={mlflow_server.uri}", "tracking.experiment=never",
            f"tracking.store_dir={tmp_path / 'store'}"]
    sweep = load_sweep([*args, "tracking.retry_timeout_s=3"])
    set_faults(delay_s=0.4)
    seen: dict = {}
    thread = stop_after_first_result(mlflow_server, "never", None, seen)
    code = cli_errors(lambda _: driver.run_sweep(sweep, worker_cls=FaultyWorker), [],
                      sweep_mod.PROG)
    thread.join(60)
    err = capsys.readouterr().err
    assert code == EXIT_ABORTED, f"a sweep that cannot record must exit {EXIT_ABORTED}: {err}"
    spools = list((tmp_path / "store" / "spool").glob("*.jsonl"))
    last = err.strip().splitlines()[-1]
    assert len(spools) == 1 and str(spools[0]) in last, f"the error names the spool: {err}"
    assert "Traceback" not in err, err

    mlflow_server.start()  # back, on the same store
    set_faults()
    again = load_sweep(args)
    assert driver.run_sweep(again, worker_cls=FaultyWorker) == 0
    out = capsys.readouterr().out
    assert "left unrecorded" in out, f"the next sweep says it delivered the spool: {out}"
    assert_store_holds_grid(mlflow_server.uri, sweep.specs, "never")
    assert not list((tmp_path / "store" / "spool").glob("*.jsonl")), "a delivered spool goes"
    statuses = {r.info.status for r in runs_in(mlflow_server.uri, "never", vocab.ROLE_SWEEP)}
    assert statuses == {"KILLED", "FINISHED"}, f"the aborted sweep is marked KILLED: {statuses}"
