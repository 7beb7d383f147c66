"""A local Ray whose raylet dies while the sweep waits for its workers: noticed within
seconds, Ray started once more and the sweep finished; if the new one dies too, one line
naming the raylet's log and exit 3 -- never the full cluster.start_timeout_s.

Each sweep here starts its own private Ray in this process (no ray_local fixture), so the
raylet the test kills is found among that Ray's own processes (its node in this process,
its session named after this process's pid): no other Ray on the machine is touched."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest
import ray
from conftest import PYTHONPATH, SMOKE, assert_store_holds_grid
from fault_workers import FaultyWorker, set_faults, starting_pids

from jobs import sweep as sweep_mod
from jobs.cli import cli_errors
from jobs.run import executor
from jobs.run import sweep as driver
from jobs.run.config import load_sweep
from jobs.vocab import EXIT_INTERNAL

pytestmark = pytest.mark.slow  # a long end-to-end module: first in the queue (conftest.py)

START_DELAY_S = 2.0  # each actor takes this long to start: the kill lands while we wait
DETECT_S = 5.0  # a dead raylet must be noticed within this


def our_raylet() -> int | None:
    """The pid of the raylet of the Ray this process started, once it is up (else None)."""
    node = getattr(ray._private.worker, "_global_node", None)
    if not ray.is_initialized() or node is None:
        return None
    assert f"_{os.getpid()}" in node.get_session_dir_path(), "not the Ray of this process"
    processes = node.all_processes.get("raylet") or []
    return processes[0].process.pid if processes else None


class Killer(threading.Thread):
    """SIGKILLs the raylet of each of the next ``times`` Rays this process starts."""

    def __init__(self, times: int):
        super().__init__(daemon=True)
        self.times, self.killed = times, []  # (pid, time.monotonic() of the kill)
        self.stop = threading.Event()

    def run(self) -> None:
        seen: set[int] = set()  # actors of the Rays killed already
        while len(self.killed) < self.times and not self.stop.wait(0.05):
            pid = our_raylet()
            if pid is None or pid in [p for p, _ in self.killed]:
                continue
            if starting_pids() - seen:  # an actor of this Ray is starting: the sweep waits
                seen |= starting_pids()
                os.kill(pid, signal.SIGKILL)
                self.killed.append((pid, time.monotonic()))


@pytest.fixture
def private_ray(monkeypatch, tmp_path):
    """The sweep starts its own Ray here; its workers import tests/ and read the fault plan
    (they inherit this environment). Yields what the executor said, with the times."""
    if ray.is_initialized():
        ray.shutdown()
    monkeypatch.setenv("PYTHONPATH", PYTHONPATH)
    monkeypatch.setenv("QLAMBDA_TEST_FAULTS", str(tmp_path / "faults"))
    said: list[tuple[float, str]] = []
    real_say = executor.say

    def say(message: str, end: str = "\n") -> None:
        said.append((time.monotonic(), message))
        real_say(message, end)

    monkeypatch.setattr(executor, "say", say)
    yield said
    if ray.is_initialized():
        ray.shutdown()


def sweep_with_kills(tmp_store, times: int, capsys):
    set_faults(start_delay_s=START_DELAY_S)
    sweep = load_sweep([*SMOKE, *tmp_store.overrides, "cluster.num_cpus=2"])
    killer = Killer(times)
    killer.start()
    try:
        code = cli_errors(lambda _: driver.run_sweep(sweep, worker_cls=FaultyWorker), [],
                          sweep_mod.PROG)
        ended = time.monotonic()
    finally:
        killer.stop.set()
        killer.join()
        set_faults()
    assert len(killer.killed) == times, f"the test killed {len(killer.killed)} raylets"
    return sweep, code, ended, killer.killed, capsys.readouterr().err


def test_a_raylet_that_dies_is_noticed_and_ray_started_once_more(private_ray, tmp_store,
                                                                 capsys):
    sweep, code, _, killed, err = sweep_with_kills(tmp_store, 1, capsys)
    assert code == 0, f"the sweep must recover from one dead raylet, exit {code}: {err}"
    restarts = [t for t, message in private_ray if "starting it once more" in message]
    assert restarts, f"the restart must be announced: {err}"
    assert restarts[0] - killed[0][1] < DETECT_S, \
        f"the dead raylet was noticed after {restarts[0] - killed[0][1]:.1f} s"
    assert "raylet.out" in err and "SIGKILL" in err, f"must say how it died, the log: {err}"
    assert_store_holds_grid(tmp_store.uri, sweep.specs)


def test_a_raylet_that_dies_again_is_one_line_naming_its_log_and_exit_3(private_ray,
                                                                       tmp_store, capsys):
    _, code, ended, killed, err = sweep_with_kills(tmp_store, 2, capsys)
    assert code == EXIT_INTERNAL, f"a Ray that died twice must exit 3, got {code}: {err}"
    ours = [line for line in err.splitlines() if line.startswith(sweep_mod.PROG)]
    assert len(ours) == 1, f"expected one error line, got: {err}"
    assert "died again" in ours[0] and "raylet.out" in ours[0], f"must name the log: {ours}"
    assert "free CPU" not in err, "a dead Ray is not a missing CPU"
    assert ended - killed[1][1] < DETECT_S + 5, \
        f"the sweep ended {ended - killed[1][1]:.1f} s after the second kill"


def test_the_sweep_returns_with_its_ray_stopped_its_shutdown_overlapping_the_report(
        private_ray, tmp_store, capsys, monkeypatch):
    """The sweep's own Ray is shut down in the background while the report is built (a
    second of waiting for its processes), and that is over when run_sweep returns: no Ray,
    no raylet, no shutdown thread left behind."""
    sweep = load_sweep([*SMOKE, *tmp_store.overrides, "cluster.num_cpus=2"])
    seen: dict[str, object] = {}

    def report(done) -> None:  # the sweep's last step: Ray is being shut down meanwhile
        seen["shutting_down"] = any(t.name == "ray-shutdown" for t in threading.enumerate())

    real_enter = executor.RayCluster.__enter__
    raylet: list[int] = []

    def enter(self):
        cluster = real_enter(self)
        raylet.append(our_raylet())
        return cluster

    monkeypatch.setattr(executor.RayCluster, "__enter__", enter)
    code = driver.run_sweep(sweep, then=report)
    assert code == 0, capsys.readouterr().err
    assert seen["shutting_down"], "the report must be built while Ray shuts down"
    assert not ray.is_initialized(), "run_sweep must return with its Ray stopped"
    assert not [t for t in threading.enumerate() if t.name == "ray-shutdown"], \
        "run_sweep must wait for Ray's shutdown before it returns"
    assert raylet and raylet[0] and not os.path.exists(f"/proc/{raylet[0]}"), \
        f"the sweep's raylet (pid {raylet}) must have exited when run_sweep returns"


def test_a_private_local_ray_starts_without_the_processes_it_has_no_use_for(private_ray):
    """No autoscaler monitor, log monitor or dashboard API server (jobs/run/local_ray.py):
    Ray's core and its agents only, and actors run on it."""
    plain = ray._private.node.Node
    cluster = executor.RayCluster(load_sweep([*SMOKE, "cluster.num_cpus=2"]).cluster)
    with cluster:
        kinds = set(ray._private.worker._global_node.all_processes)
        answer = ray.get(ray.remote(num_cpus=1)(lambda: 41).remote())
    cluster.wait_stopped()
    assert answer == 41, "a task must run on the lean Ray"
    assert {"gcs_server", "raylet"} <= kinds, f"Ray's core is missing: {sorted(kinds)}"
    unused = kinds & {"monitor", "log_monitor", "dashboard"}
    assert not unused, f"the private Ray started {sorted(unused)}"
    assert ray._private.node.Node is plain, "Ray's own Node must be back after the start"
