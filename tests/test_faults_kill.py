"""SIGKILL, for real. A worker process killed mid-run (by its PID, from outside) is replaced
and its point redone; the driver killed mid-sweep leaves its runs RUNNING, and the next
invocation of the same sweep marks them KILLED, keeps what finished and redoes the rest.
Each test ends with the store holding the grid once, with an undisturbed run's metrics."""

from __future__ import annotations

import os
import re
import signal
import socket
import threading

import pytest
from conftest import SMOKE, assert_store_holds_grid, run_cli, runs_in, start_cli, wait_for
from fault_workers import FaultyWorker, running_pid, set_faults

from jobs import vocab
from jobs.run import sweep as driver
from jobs.run.config import load_sweep
from jobs.vocab import TAG_ATTEMPTS, TAG_WORKER

pytestmark = pytest.mark.slow  # a long end-to-end module: first in the queue (conftest.py)


def statuses(uri: str) -> dict[str, list[str]]:
    """run key -> statuses of its child runs ({} while the store is being created)."""
    out: dict[str, list[str]] = {}
    try:
        points = runs_in(uri, role=vocab.ROLE_POINT)
    except Exception:  # noqa: BLE001 - no store yet
        return out
    for run in points:
        out.setdefault(run.data.tags[vocab.TAG_RUN_KEY], []).append(run.info.status)
    return out


def finished(uri: str) -> int:
    return sum(v.count("FINISHED") for v in statuses(uri).values())


def test_worker_killed_mid_run_is_replaced_and_its_point_redone(ray_local, tmp_store):
    sweep = load_sweep([*SMOKE, *tmp_store.overrides])
    victim = sweep.specs[2]
    set_faults(stall_once=[victim.key])  # its first attempt sleeps: the kill lands mid-run
    killed: dict[str, int] = {}

    def kill_the_victim():
        pid = wait_for(lambda: running_pid(victim.key), 120, "the victim's run to start")
        os.kill(pid, signal.SIGKILL)
        killed["pid"] = pid

    killer = threading.Thread(target=kill_the_victim, daemon=True)
    killer.start()
    assert driver.run_sweep(sweep, worker_cls=FaultyWorker) == 0, "the sweep completes"
    killer.join(10)
    assert killed, "the victim's worker process was never killed"
    runs = assert_store_holds_grid(tmp_store.uri, sweep.specs)
    parent = runs_in(tmp_store.uri, role=vocab.ROLE_SWEEP)[0]
    assert parent.info.status == "FINISHED" and parent.data.metrics["worker_deaths"] >= 1, \
        "the death is noticed and recorded on the parent run"
    redone = next(r for r in runs if r.data.tags[vocab.TAG_RUN_KEY] == victim.key)
    assert redone.data.tags[TAG_ATTEMPTS] == "2", "the killed run was started a second time"
    assert redone.data.tags[TAG_WORKER] != f"{socket.gethostname()}:{killed['pid']}", \
        "the result comes from a live worker, not the killed one"


# 12 runs of 3M steps (~0.1-0.5 s each): long enough to kill the driver in the middle
DRIVER = ["experiment=smoke", "report=false", "seeds=[0,1]", "run.steps=3000000",
          "run.monitor_every=100000", "run.final_window=10000", "cluster.num_cpus=2"]


def test_driver_killed_mid_sweep_is_resumed_by_the_next_invocation(tmp_path):
    store = tmp_path / "qlambda-runs"
    args = [*DRIVER, f"tracking.store_dir={store}"]
    uri = f"sqlite:///{store / 'mlflow.db'}"
    sweep = load_sweep(args)
    proc = start_cli(args, cwd=tmp_path)
    try:
        def progressed():
            if proc.poll() is not None:
                raise AssertionError(f"the sweep ended before the kill: {proc.communicate()}")
            return finished(uri) >= 2

        wait_for(progressed, 300, "two finished child runs")
        os.kill(proc.pid, signal.SIGKILL)  # the driver alone: no handler, no cleanup
        proc.wait(30)
    finally:
        try:  # then whatever it left of its private Ray (its process group, which we made)
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
    at_kill = statuses(uri)
    kept = {k for k, v in at_kill.items() if "FINISHED" in v}
    left_running = {r.info.run_id for r in runs_in(uri, role=vocab.ROLE_POINT)
                    if r.info.status == "RUNNING"}
    assert 0 < len(kept) < len(sweep.specs), f"the kill must land mid-sweep: {at_kill}"
    dead_parent = runs_in(uri, role=vocab.ROLE_SWEEP)[0]
    assert dead_parent.info.status == "RUNNING", "a SIGKILLed driver cannot end its parent run"
    kept_ids = {r.info.run_id for r in runs_in(uri, role=vocab.ROLE_POINT)
                if r.info.status == "FINISHED"}

    again = run_cli(args, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    runs = assert_store_holds_grid(uri, sweep.specs)
    assert kept_ids <= {r.info.run_id for r in runs}, "runs finished before the kill are kept"
    parents = {r.info.run_id: r.info.status for r in runs_in(uri, role=vocab.ROLE_SWEEP)}
    assert parents[dead_parent.info.run_id] == "KILLED", "the dead driver's parent is KILLED"
    replayed = re.search(r"recorded (\d+) result\(s\) left unrecorded", again.stdout)
    replayed = int(replayed.group(1)) if replayed else 0
    after = {r.info.run_id: r.info.status for r in runs_in(uri, role=vocab.ROLE_POINT)}
    ended = sorted(after[run_id] for run_id in left_running)
    assert ended == ["FINISHED"] * replayed + ["KILLED"] * (len(left_running) - replayed), \
        f"the dead driver's RUNNING runs: its spooled results FINISHED, the rest KILLED: {ended}"
    skipped = len(kept) + replayed
    assert f"{len(sweep.specs) - skipped} finished, {skipped} skipped" in again.stdout, \
        f"finished (and spooled) points are skipped, not redone: {again.stdout}"
