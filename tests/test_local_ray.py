"""The lean private local Ray (jobs.run.local_ray): its wait for the raylet's registration,
faked and real, and its minimal dashboard agent, started without its modules."""

from __future__ import annotations

import itertools
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import ray

from jobs.run import local_ray

NODE_ID = "ab" * 28


class FakeInfo(SimpleNamespace):
    ALIVE = 0


class FakeGcs:
    """A GCS in which the node registers on the ``alive_at``-th ask (never: None)."""

    def __init__(self, alive_at: int | None):
        self.alive_at, self.asks = alive_at, 0

    def get_all_node_info(self, timeout=None):
        self.asks += 1
        if self.alive_at is None or self.asks < self.alive_at:
            return {}
        return {"key": FakeInfo(node_id=bytes.fromhex(NODE_ID), state=FakeInfo.ALIVE)}


class FakeRaylet:
    def __init__(self, exits_at: int | None):
        self.polls, self.exits_at = itertools.count(1), exits_at

    def poll(self):
        return 1 if self.exits_at is not None and next(self.polls) >= self.exits_at else None


def fake_node(gcs: FakeGcs, raylet: FakeRaylet):
    return SimpleNamespace(get_gcs_client=lambda: gcs, node_id=NODE_ID,
                           all_processes={"raylet": [SimpleNamespace(process=raylet)]})


def test_the_wait_ends_when_the_raylet_has_registered():
    gcs = FakeGcs(alive_at=4)
    local_ray.await_registration(fake_node(gcs, FakeRaylet(None)), poll_s=0.001)
    assert gcs.asks == 4, f"asked the GCS {gcs.asks} times, the node was alive at the 4th"


def test_a_raylet_that_exits_during_the_wait_fails_the_start_at_once():
    gcs = FakeGcs(alive_at=None)
    with pytest.raises(RuntimeError, match="raylet exited with code 1"):
        local_ray.await_registration(fake_node(gcs, FakeRaylet(exits_at=3)), poll_s=0.001)
    assert gcs.asks == 3, "the raylet's exit must be noticed at the next ask"


def test_the_wait_leaves_it_to_ray_when_its_private_api_moved_or_time_runs_out():
    local_ray.await_registration(SimpleNamespace())  # no GCS client, no processes: returns
    gcs = FakeGcs(alive_at=None)
    local_ray.await_registration(fake_node(gcs, FakeRaylet(None)), poll_s=0.001, wait_s=0.05)
    assert gcs.asks >= 2, "the wait must ask the GCS again until its bound"


def _agent_command(raylet_pid: int) -> str:
    """The command the raylet ``raylet_pid`` starts its dashboard agent with (the agent's
    own command line is its process title)."""
    argv = Path(f"/proc/{raylet_pid}/cmdline").read_bytes().decode().split("\0")
    return next(a for a in argv if a.startswith("--dashboard_agent_command="))


def test_the_lean_head_is_registered_before_rays_own_wait_and_its_agent_is_minimal(
        monkeypatch):
    """Ray's own wait for the raylet polls once a second: when it first asks, the lean head
    has already seen the node alive, so it never sleeps."""
    services = ray._private.services
    plain_get_node, seen = services.get_node, []

    def get_node(gcs_address, node_id):
        client = ray._raylet.GcsClient(address=gcs_address)
        seen.append(any(info.node_id.hex() == node_id and info.state == type(info).ALIVE
                        for info in client.get_all_node_info(timeout=5).values()))
        return plain_get_node(gcs_address, node_id)

    monkeypatch.setattr(services, "get_node", get_node)
    if ray.is_initialized():
        ray.shutdown()
    with local_ray.lean_head(dashboard=False) as lean:
        ray.init(address="local", num_cpus=1, include_dashboard=False, logging_level="WARNING",
                 _system_config=local_ray.system_config(False))
    try:
        assert lean, "the lean head was not used"
        assert seen and seen[0], f"Ray's own wait asked before the raylet registered: {seen}"
        raylet = ray._private.worker._global_node.all_processes["raylet"][0].process
        command = _agent_command(raylet.pid)
        assert "--minimal" in command.split(), \
            f"the lean head's dashboard agent must be minimal: {command}"
        assert command.split()[1:3] == ["-u", local_ray.LEAN_AGENT], \
            f"the lean head's dashboard agent must start through its launcher: {command}"
        log = Path(ray._private.worker._global_node.get_logs_dir_path()) / "dashboard_agent.log"
        deadline = time.monotonic() + 30
        while "Loaded 0 modules." not in _text(log) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert "Loaded 0 modules." in _text(log), f"the agent loaded modules: {_text(log)}"
        time.sleep(1)  # the plain agent's event module logs an error every few seconds
        errors = [line for line in _text(log).splitlines() if "ERROR" in line]
        assert not errors, f"the lean head's dashboard agent logged errors: {errors}"
    finally:
        ray.shutdown()


def _text(path: Path) -> str:
    return path.read_text(errors="replace") if path.exists() else ""
