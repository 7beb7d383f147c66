"""Who a driver is and whether it is still at work: the one judgement the spool hand-off,
the lease of RUNNING sweeps and the marking of dead drivers' sweeps all rely on."""

import os
import socket
import subprocess
import time
from types import SimpleNamespace

from jobs import vocab
from jobs.run import spool, tracking


def test_a_live_process_of_this_host_is_alive_and_gone_once_it_exits():
    other = subprocess.Popen(["sleep", "60"])
    try:
        driver = f"{socket.gethostname()}:{other.pid}"
        assert spool.driver_state(driver) == spool.ALIVE
        assert spool.driver_alive({"driver": driver}), "a live driver's spool was taken over"
    finally:
        other.kill()
        other.wait()
    assert spool.driver_state(driver) == spool.GONE
    assert not spool.driver_alive({"driver": driver}), "a dead driver's spool is never replayed"


def test_this_very_process_is_gone_its_earlier_sweeps_are_over():
    assert spool.driver_id() == f"{socket.gethostname()}:{os.getpid()}"
    assert spool.driver_state(spool.driver_id()) == spool.GONE


def test_another_hosts_driver_or_no_driver_is_not_ours_to_judge():
    for driver in ("elsewhere.invalid:1", "", "no-pid-here", f"{socket.gethostname()}:abc"):
        assert spool.driver_state(driver) == spool.ELSEWHERE, driver
        assert not spool.driver_alive({"driver": driver}), driver
    assert not spool.driver_alive({}), "a spool without a driver is replayed"


def test_one_poll_looks_up_each_holders_sweep_once():
    now = time.time()
    sweep = SimpleNamespace(
        info=SimpleNamespace(status=vocab.RUNNING, start_time=now * 1000),
        data=SimpleNamespace(tags={vocab.TAG_DRIVER: "elsewhere.invalid:1",
                                   vocab.TAG_HEARTBEAT: f"{now:.0f}"}))
    asked = []
    tracker = tracking.Tracker.__new__(tracking.Tracker)  # no store: only its client is used
    tracker._client = SimpleNamespace(get_run=lambda run_id: asked.append(run_id) or sweep)
    lease = SimpleNamespace(info=SimpleNamespace(status=vocab.RUNNING),
                            data=SimpleNamespace(tags={vocab.TAG_PARENT: "rival"}))
    parents = {}
    assert all(tracker.lease_live(lease, parents) for _ in range(3)), "a live lease was lost"
    assert asked == ["rival"], f"one poll asked for the holder's sweep {len(asked)} times"
    sweep.data.tags[vocab.TAG_HEARTBEAT] = f"{now - 10 * vocab.LEASE_S:.0f}"
    assert tracker.lease_live(lease, parents), "an answer of this poll was not kept"
    assert not tracker.lease_live(lease), "a lease whose driver fell silent is still live"
