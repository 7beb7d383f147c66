"""The lean private local Ray (jobs.run.local_ray): its wait for the raylet's registration,
faked and real, and its agents' stand-ins (jobs/run/lean_agent.py) in a real Ray."""

from __future__ import annotations

import itertools
import os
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


@pytest.mark.parametrize("dashboard", [False, True])
def test_local_sockets_are_retried_often_and_as_patiently_as_rays_default(dashboard):
    """Ray retries a local socket that is not listening yet (the raylet's object store, a
    worker's raylet) every raylet_client_connect_timeout_milliseconds, 1 s by default: a
    private Ray retries sooner, and gives up no sooner than Ray's 10 x 1 s."""
    config = local_ray.system_config(dashboard)
    every = config["raylet_client_connect_timeout_milliseconds"]
    assert every <= 100, f"a socket retried every {every} ms"
    assert every * config["raylet_client_num_connect_attempts"] >= 10 * 1000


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


def _agent_commands(raylet_pid: int) -> dict[str, list[str]]:
    """The commands the raylet ``raylet_pid`` starts its two agents with, from its own."""
    argv = Path(f"/proc/{raylet_pid}/cmdline").read_bytes().decode().split("\0")
    flags = {"dashboard": "--dashboard_agent_command=",
             "runtime_env": "--runtime_env_agent_command="}
    return {kind: next(a for a in argv if a.startswith(flag))[len(flag):].split()
            for kind, flag in flags.items()}


def _start_lean(runtime_envs: bool = False, **init) -> bool:
    if ray.is_initialized():
        ray.shutdown()
    with local_ray.lean_head(dashboard=False, runtime_envs=runtime_envs) as lean:
        ray.init(address="local", num_cpus=1, include_dashboard=False, logging_level="WARNING",
                 _system_config=local_ray.system_config(False), **init)
    return lean


def _raylet():
    return ray._private.worker._global_node.all_processes["raylet"][0].process


def test_the_lean_head_is_registered_before_rays_own_wait_and_its_agents_are_stand_ins(
        monkeypatch):
    """Ray's own wait for the raylet polls once a second: when it first asks, the lean head
    has already seen the node alive, so it never sleeps. Its agents are the stand-ins, and
    they wrote the ports Ray reads where Ray reads them."""
    services = ray._private.services
    plain_get_node, seen = services.get_node, []

    def get_node(gcs_address, node_id):
        client = ray._raylet.GcsClient(address=gcs_address)
        seen.append(any(info.node_id.hex() == node_id and info.state == type(info).ALIVE
                        for info in client.get_all_node_info(timeout=5).values()))
        return plain_get_node(gcs_address, node_id)

    monkeypatch.setattr(services, "get_node", get_node)
    lean = _start_lean()
    try:
        assert lean, "the lean head was not used"
        assert seen and seen[0], f"Ray's own wait asked before the raylet registered: {seen}"
        commands = _agent_commands(_raylet().pid)
        for kind, command in commands.items():
            assert command[1:4] == ["-u", local_ray.LEAN_AGENT, kind], \
                f"the lean head's {kind} agent must be the stand-in: {command}"
        node = ray._private.worker._global_node
        raylet = ray._raylet
        ports = {name: Path(node.get_session_dir_path(),
                            raylet.get_port_filename(node.node_id, name)).read_text()
                 for name in (raylet.METRICS_AGENT_PORT_NAME, raylet.METRICS_EXPORT_PORT_NAME,
                              raylet.DASHBOARD_AGENT_LISTEN_PORT_NAME,
                              raylet.RUNTIME_ENV_AGENT_PORT_NAME)}
        assert int(ports.pop(raylet.RUNTIME_ENV_AGENT_PORT_NAME)) > 0, \
            "the runtime env stand-in must write the port it listens on"
        assert set(ports.values()) == {"-1"}, f"the dashboard stand-in's ports: {ports}"

        @ray.remote(num_cpus=1)
        class Echo:
            def pid(self):
                return os.getpid()

        first = Echo.remote()
        assert ray.get(first.pid.remote(), timeout=60) > 0, "an actor must run on a lean head"
        ray.kill(first)
        assert ray.get(Echo.remote().pid.remote(), timeout=60) > 0, \
            "a replacement actor must start on a lean head"
        log = Path(node.get_logs_dir_path()) / "runtime_env_agent.log"
        assert not log.exists(), f"the raylet asked the stand-in for a runtime env: {_text(log)}"
    finally:
        ray.shutdown()


def test_runtime_envs_keep_rays_own_runtime_env_agent():
    """cluster.ship_code=true gives the actors a runtime environment: Ray's own agent must
    build it (the dashboard agent is still the stand-in)."""
    lean = _start_lean(runtime_envs=True)
    try:
        assert lean, "the lean head was not used"
        commands = _agent_commands(_raylet().pid)
        assert commands["dashboard"][2:4] == [local_ray.LEAN_AGENT, "dashboard"], commands
        assert local_ray.LEAN_AGENT not in commands["runtime_env"], \
            f"runtime envs need Ray's own runtime env agent: {commands['runtime_env']}"

        @ray.remote(num_cpus=1, runtime_env={"env_vars": {"QLAMBDA_PROBE": "shipped"}})
        def probe():
            return os.environ.get("QLAMBDA_PROBE")

        assert ray.get(probe.remote(), timeout=120) == "shipped", \
            "a runtime env must reach the worker"
    finally:
        ray.shutdown()


def _text(path: Path) -> str:
    return path.read_text(errors="replace") if path.exists() else ""


def test_a_runtime_env_ray_gives_the_job_itself_keeps_rays_own_runtime_env_agent(monkeypatch):
    """A runtime env hook, a job submission's config or a driver under ``uv run`` give the
    job a runtime env the stand-in cannot build: Ray's own runtime env agent must start."""
    from ray._private.runtime_env import uv_runtime_env_hook

    for name in local_ray.RUNTIME_ENV_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(uv_runtime_env_hook, "_get_uv_run_cmdline", lambda: None)
    assert local_ray.job_runtime_env() is False
    asked = []
    monkeypatch.setattr(local_ray, "lean_node_class",
                        lambda runtime_envs=False: asked.append(runtime_envs))
    for name in local_ray.RUNTIME_ENV_VARIABLES:
        with monkeypatch.context() as env:
            env.setenv(name, "set")
            assert local_ray.job_runtime_env(), f"{name} gives the job a runtime env"
            with local_ray.lean_head(dashboard=False):
                pass
    monkeypatch.setattr(uv_runtime_env_hook, "_get_uv_run_cmdline", lambda: ["uv", "run", "x"])
    assert local_ray.job_runtime_env(), "uv run gives the job a runtime env"
    with local_ray.lean_head(dashboard=False):
        pass
    assert asked == [True] * (len(local_ray.RUNTIME_ENV_VARIABLES) + 1), asked
    kinds = local_ray._stand_ins(runtime_envs=True)
    assert ray._private.ray_constants.PROCESS_TYPE_RUNTIME_ENV_AGENT not in kinds, kinds


def test_shipped_code_reaches_the_workers_from_the_job_runtime_env(tmp_path):
    """cluster.ship_code=true: qlambda and jobs are the job's py_modules (Ray takes local
    folders at the job level only): a worker's sys.path holds what Ray unpacked of each, which
    is what a node without qlambda installed imports."""
    from conftest import SMOKE

    from jobs.run.config import load_sweep
    from jobs.run.executor import RayCluster

    if ray.is_initialized():
        ray.shutdown()
    sweep = load_sweep([*SMOKE, f"tracking.store_dir={tmp_path}", "cluster.ship_code=true"])

    @ray.remote(num_cpus=1)
    def shipped():
        import sys

        return sorted(name for entry in sys.path if "runtime_resources" in entry
                      for name in ("qlambda", "jobs")
                      if Path(entry, name, "__init__.py").is_file())

    with RayCluster(sweep.cluster):
        found = ray.get(shipped.remote(), timeout=120)
    assert found == ["jobs", "qlambda"], f"the packages a worker finds shipped: {found}"
