"""Failures: a run that raises is retried, then recorded FAILED with its error while the
others finish and the sweep exits non-zero listing it; an actor process that dies is
replaced and its run redone; Ctrl-C / SIGTERM marks in-flight runs KILLED, keeps finished
ones, and the next invocation resumes."""

from __future__ import annotations

import os
import signal

import pytest
from conftest import SMOKE, runs_in, start_cli, wait_for
from fault_workers import FaultyWorker, set_faults

from jobs import sweep as sweep_mod
from jobs import vocab
from jobs.cli import cli_errors
from jobs.run import sweep as driver
from jobs.run.config import load_sweep
from jobs.vocab import EXIT_RUNS_FAILED, TAG_ATTEMPTS, TAG_ERROR

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("ray_local")]


def statuses(uri: str) -> dict[str, list[str]]:
    """run key -> statuses of its child runs."""
    out: dict[str, list[str]] = {}
    for run in runs_in(uri, role=vocab.ROLE_POINT):
        out.setdefault(run.data.tags[vocab.TAG_RUN_KEY], []).append(run.info.status)
    return out


def test_failing_run_is_retried_then_failed_and_the_rest_finish(tmp_store, capsys):
    sweep = load_sweep([*SMOKE, *tmp_store.overrides, "max_retries=2"])
    broken, flaky = sweep.specs[1], sweep.specs[4]
    set_faults(raise_always=[broken.key], raise_once=[flaky.key])
    code = cli_errors(lambda _: driver.run_sweep(sweep, worker_cls=FaultyWorker), [],
                      sweep_mod.PROG)
    err = capsys.readouterr().err
    assert code == EXIT_RUNS_FAILED, "a sweep with a failed run must exit non-zero"
    assert broken.label() in err and "injected failure" in err, f"must list the failure: {err}"
    assert flaky.label() not in err, "a run that succeeded on retry is not a failure"

    runs = {r.data.tags[vocab.TAG_RUN_KEY]: r
            for r in runs_in(tmp_store.uri, role=vocab.ROLE_POINT)}
    assert runs[broken.key].info.status == "FAILED"
    assert "injected failure" in runs[broken.key].data.tags[TAG_ERROR]
    assert runs[broken.key].data.tags[TAG_ATTEMPTS] == "3", "1 try + max_retries=2 retries"
    assert runs[broken.key].data.params["algorithm"] == broken.algorithm, "params even if FAILED"
    assert runs[flaky.key].info.status == "FINISHED"
    assert runs[flaky.key].data.tags[TAG_ATTEMPTS] == "2"
    others = [s for s in sweep.specs if s.key != broken.key]
    assert all(runs[s.key].info.status == "FINISHED" for s in others), "the others finish"
    parent = runs_in(tmp_store.uri, role=vocab.ROLE_SWEEP)[0]
    assert parent.info.status == "FAILED" and parent.data.metrics["runs_failed"] == 1

    set_faults()  # fixed: the next invocation redoes only the failed point
    assert driver.run_sweep(sweep, worker_cls=FaultyWorker) == 0
    after = statuses(tmp_store.uri)
    assert sorted(after[broken.key]) == ["FAILED", "FINISHED"], after[broken.key]
    assert all(after[s.key] == ["FINISHED"] for s in others), "finished runs are not redone"


def test_dead_worker_is_replaced_and_its_run_redone(tmp_store):
    sweep = load_sweep([*SMOKE, *tmp_store.overrides, "seeds=[1]"])
    victim = sweep.specs[3]
    set_faults(exit_once=[victim.key])
    assert driver.run_sweep(sweep, worker_cls=FaultyWorker) == 0
    assert statuses(tmp_store.uri) == {s.key: ["FINISHED"] for s in sweep.specs}, \
        "every point must finish exactly once despite the worker's death"
    parent = runs_in(tmp_store.uri, role=vocab.ROLE_SWEEP)[0]
    assert parent.data.metrics["worker_deaths"] >= 1, "the death must be noticed"
    victim_run = [r for r in runs_in(tmp_store.uri, role=vocab.ROLE_POINT)
                  if r.data.tags[vocab.TAG_RUN_KEY] == victim.key][0]
    assert int(victim_run.data.tags[TAG_ATTEMPTS]) >= 2, "the victim was run again"


# --- interruption, through the real command line -------------------------------------------------
LONG = ["experiment=smoke", "report=false", "maze.count=4", "seeds=[0,1]", "run.steps=2000000",
        "run.monitor_every=100000", "run.final_window=10000"]  # 24 runs of ~0.05-0.4 s


def interrupt(args: list[str], cwd, uri: str, how: str, after: int) -> tuple[str, str, int]:
    """Start the sweep, wait until more than ``after`` child runs FINISHED, then interrupt
    it: "ctrl-c" is what a terminal does (SIGINT to the whole foreground process group),
    "sigterm" what a scheduler or `kill` does (SIGTERM to the driver alone)."""
    proc = start_cli(args, cwd=cwd)
    try:
        def progressed():
            if proc.poll() is not None:
                raise AssertionError(f"the sweep ended before the signal: {proc.communicate()}")
            try:
                return sum(v.count("FINISHED") for v in statuses(uri).values()) > after
            except Exception:  # noqa: BLE001 - the store is being created
                return False

        wait_for(progressed, 600, f"more than {after} finished child runs")
        if how == "ctrl-c":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            os.kill(proc.pid, signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return out, err, proc.returncode


def check_interrupted(uri: str, out: str, err: str, code: int, expected: int) -> set[str]:
    assert code == expected, f"exit {code}, expected {expected}: {err}"
    assert "interrupted" in out, out
    now = statuses(uri)
    assert "RUNNING" not in [s for v in now.values() for s in v], \
        f"no child run may be left RUNNING: {now}"
    newest = max(runs_in(uri, role=vocab.ROLE_SWEEP), key=lambda r: r.info.start_time)
    assert newest.info.status == "KILLED", "the interrupted sweep's parent is KILLED"
    return {k for k, v in now.items() if "FINISHED" in v}


def test_interrupt_marks_in_flight_killed_and_the_next_invocation_resumes(tmp_path):
    store = tmp_path / "qlambda-runs"
    args = [*LONG, f"tracking.store_dir={store}"]
    uri = f"sqlite:///{store / 'mlflow.db'}"
    keys = set(load_sweep(args).keys)

    out, err, code = interrupt(args, tmp_path, uri, "ctrl-c", after=0)
    first = check_interrupted(uri, out, err, code, 130)
    assert first and len(first) < len(keys), "some runs finished and are kept, not all"
    first_ids = {r.info.run_id for r in runs_in(uri, role=vocab.ROLE_POINT)
                 if r.info.status == "FINISHED"}

    out, err, code = interrupt(args, tmp_path, uri, "sigterm", after=len(first))
    second = check_interrupted(uri, out, err, code, 143)
    assert first < second < keys, "the second invocation resumed: it added runs, kept the rest"
    assert f"{len(first)} skipped" in out, "finished points are skipped, not redone"

    proc = start_cli(args, cwd=tmp_path)
    out, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err
    finished = [k for k, v in statuses(uri).items() for s in v if s == "FINISHED"]
    assert sorted(finished) == sorted(keys), "every grid point FINISHED exactly once"
    assert f"{len(keys) - len(second)} finished, {len(second)} skipped" in out, out
    assert first_ids <= {r.info.run_id for r in runs_in(uri, role=vocab.ROLE_POINT)
                         if r.info.status == "FINISHED"}, "the first runs were kept as they were"
