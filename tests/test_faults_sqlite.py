"""SQLite contention: another process holding the default store's file locked (an exclusive
transaction, as a long `mlflow gc` or a careless script would) for a few seconds in the
middle of a sweep does not crash it; its writes wait, and every run lands."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest
from conftest import SMOKE, assert_store_holds_grid, runs_in, wait_for
from fault_workers import FaultyWorker, set_faults

from jobs import vocab
from jobs.run import sweep as driver
from jobs.run.config import load_sweep

pytestmark = pytest.mark.usefixtures("ray_local")
HOLD_S = 4.0
LOCKER = """import sqlite3, sys, time
con = sqlite3.connect(sys.argv[1], timeout=60, isolation_level=None)
con.execute("BEGIN EXCLUSIVE")
print("locked", flush=True)
time.sleep(float(sys.argv[2]))
con.execute("COMMIT")
"""


def test_store_locked_by_another_process_does_not_crash_the_sweep(tmp_store):
    sweep = load_sweep([*SMOKE, "seeds=[0,1]", *tmp_store.overrides])
    set_faults(delay_s=0.3)
    seen: dict = {}

    def lock_the_store():
        def first():
            try:
                return sum(r.info.status == "FINISHED"
                           for r in runs_in(tmp_store.uri, role=vocab.ROLE_POINT))
            except Exception:  # noqa: BLE001 - the store is being created
                return 0

        seen["finished_before"] = wait_for(first, 120, "the first recorded run")
        locker = subprocess.Popen([sys.executable, "-c", LOCKER,
                                   str(tmp_store.dir / "mlflow.db"), str(HOLD_S)],
                                  stdout=subprocess.PIPE, text=True)
        assert locker.stdout.readline().strip() == "locked"
        started = time.monotonic()
        locker.wait(60)
        seen["held_s"] = time.monotonic() - started

    thread = threading.Thread(target=lock_the_store, daemon=True)
    thread.start()
    assert driver.run_sweep(sweep, worker_cls=FaultyWorker) == 0, "the sweep completes"
    thread.join(60)
    assert seen.get("held_s", 0) >= HOLD_S, f"the store was held locked: {seen}"
    assert seen["finished_before"] < len(sweep.specs), "the lock hit the middle of the sweep"
    assert_store_holds_grid(tmp_store.uri, sweep.specs)


def test_a_fresh_store_appears_complete_or_not_at_all(tmp_store):
    """A reader that opened a half-made store (`mlflow ui`, jobs.table1, a test polling for
    runs) would run MLflow's migrations on it too, and two migrations on one file leave it
    unusable for good: the store's path only ever holds a complete store."""
    import sqlite3

    from jobs.run.tracking import Tracker

    sweep = load_sweep([*SMOKE, *tmp_store.overrides])
    path = tmp_store.dir / "mlflow.db"
    seen, done = [], threading.Event()

    def poll():
        while not done.is_set():
            if path.exists():
                con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
                try:
                    tables = {r[0] for r in con.execute(
                        "select name from sqlite_master where type='table'")}
                    seen.append({"alembic_version", "experiments", "runs"} <= tables
                                and con.execute("select count(*) from alembic_version")
                                .fetchone()[0] == 1)
                finally:
                    con.close()
            time.sleep(0.01)

    reader = threading.Thread(target=poll, daemon=True)
    reader.start()
    try:
        experiment = Tracker(sweep.tracking).ensure_experiment()
        time.sleep(0.1)
    finally:
        done.set()
        reader.join(10)
    assert seen and all(seen), "the reader saw the store only complete"
    assert {p.name for p in tmp_store.dir.iterdir()} <= {"mlflow.db", "mlflow.db-wal",
                                                         "mlflow.db-shm"}, "nothing left beside it"
    con = sqlite3.connect(path)
    assert con.execute("pragma journal_mode").fetchone()[0] == "wal"
    con.close()
    assert Tracker(sweep.tracking).ensure_experiment() == experiment, "an existing store is kept"
