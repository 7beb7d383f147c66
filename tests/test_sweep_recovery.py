"""Nothing computed is lost: a result that could not be recorded stays in the local spool and
the next sweep records it instead of recomputing it; sweeps left RUNNING by a driver that
died are marked KILLED by the next sweep."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import SMOKE, runs_in

from jobs import sweep as sweep_mod
from jobs import vocab
from jobs.cli import cli_errors
from jobs.run import sweep as driver
from jobs.run import tracking
from jobs.run.config import load_sweep
from jobs.vocab import EXIT_ABORTED

pytestmark = pytest.mark.usefixtures("ray_local")


def test_unrecorded_result_is_spooled_and_recorded_by_the_next_sweep(tmp_store, monkeypatch,
                                                                      capsys):
    sweep = load_sweep([*SMOKE, *tmp_store.overrides, "tracking.retry_timeout_s=0"])
    real = tracking.Tracker.finish_child
    calls = []

    def store_goes_away(self, run_id, spec, payload, attempts):
        calls.append(spec.key)
        if len(calls) == 3:  # the third result cannot be written, whatever we try
            raise tracking.TrackingError("log_batch failed (test): the store went away")
        return real(self, run_id, spec, payload, attempts)

    monkeypatch.setattr(tracking.Tracker, "finish_child", store_goes_away)
    code = cli_errors(lambda _: driver.run_sweep(sweep), [], sweep_mod.PROG)
    err = capsys.readouterr().err
    assert code == EXIT_ABORTED, f"a sweep that cannot record must abort: {err}"
    spools = list((tmp_store.dir / "spool").glob("*.jsonl"))
    assert len(spools) == 1 and str(spools[0]) in err, f"the error says where results are: {err}"
    lost_key = calls[2]
    assert "RUNNING" not in {r.info.status for r in runs_in(tmp_store.uri)}, \
        "an aborted sweep leaves no run claiming to run"

    monkeypatch.setattr(tracking.Tracker, "finish_child", real)
    assert driver.run_sweep(sweep) == 0
    out = capsys.readouterr().out
    assert "recorded 1 result(s) left unrecorded" in out, out
    assert "3 finished, 3 skipped" in out, "2 recorded + 1 replayed are skipped, not recomputed"
    finished = [r for r in runs_in(tmp_store.uri, role=vocab.ROLE_POINT)
                if r.info.status == "FINISHED"]
    assert sorted(r.data.tags[vocab.TAG_RUN_KEY] for r in finished) == sorted(sweep.keys), \
        "every grid point FINISHED exactly once"
    assert not list((tmp_store.dir / "spool").glob("*.jsonl")), "a delivered spool is removed"
    replayed = [r for r in finished if r.data.tags[vocab.TAG_RUN_KEY] == lost_key][0]
    assert vocab.M_FINAL in replayed.data.metrics and \
        replayed.data.tags[vocab.TAG_PARENT], "the replayed run is complete"


def test_sweep_left_running_by_a_dead_driver_is_marked_killed(tmp_store):
    sweep = load_sweep([*SMOKE, *tmp_store.overrides, "maze.count=1"])
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    tracker = tracking.Tracker(sweep.tracking)
    tracker.ensure_experiment()
    import socket

    parent = tracker.client.create_run(tracker.experiment_id, tags={
        vocab.TAG_ROLE: vocab.ROLE_SWEEP, vocab.TAG_DRIVER: f"{socket.gethostname()}:{dead}"})
    child = tracker.start_child(sweep.specs[0], parent.info.run_id, {})
    assert driver.run_sweep(sweep) == 0
    client = tmp_store.client()
    assert client.get_run(parent.info.run_id).info.status == "KILLED"
    assert client.get_run(child).info.status == "KILLED"
    finished = [r.data.tags[vocab.TAG_RUN_KEY] for r in runs_in(tmp_store.uri,
                role=vocab.ROLE_POINT) if r.info.status == "FINISHED"]
    assert sorted(finished) == sorted(sweep.keys), "its grid points are done by the new sweep"
