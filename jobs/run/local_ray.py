"""A private local Ray, started lean: the default sweep's Ray, which only this sweep uses.

``ray.init(address="local")`` starts, besides Ray's core (GCS, raylet and its two agents),
three Python processes that a private, fixed-size Ray without a dashboard has no use for:
the autoscaler's monitor (nothing to scale), the dashboard's API server (with
``include_dashboard=False`` it serves Ray's usage statistics only, and ``ray.init`` waits
1.3 s for it to come up) and the log monitor (it copies the actors' output to the driver's
terminal; without it that output stays in the session's logs, ``worker-*.out``/``.err``,
which the sweep names when Ray fails). Measured here (2 cores): ``ray.init`` 1.5 s instead of
3.6 s, two actors ready 0.9 s later either way, and about 2 CPU-s less.

It also waits for its raylet to register more closely than Ray does: Ray's own wait
(``GlobalStateAccessor::GetNode``) asks the GCS once a second, and the raylet registers once
its two agents are up, about 1.2 s after it starts here, so ``ray.init`` slept until the
next second (``get_node`` took 2.0 s of a 2.7 s ``ray.init``). The lean head asks every
20 ms first, and a raylet that exits meanwhile fails the start at once.

The raylet's two agents are stand-ins that import nothing of Ray (jobs/run/lean_agent.py):
the dashboard agent serves a dashboard there is none of, and the runtime env agent builds
runtime environments that the sweep's actors do not ask for (with ``cluster.ship_code=true``
they do, and Ray's own runtime env agent starts). The raylet registers once both have
written their ports, so Ray's own agents, which import Ray first (1.0 and 0.5-0.7 CPU-s),
held up its start: measured here, ``ray.init`` 0.8-0.9 s instead of 1.4-1.75, and 0.9 CPU-s
less until two actors are ready. Ray's test for the dashboard's packages is also told that
they are missing (``get_dashboard_dependency_error``): finding out imported them into the
sweep's process (0.4 s of ``ray.init``, before the raylet starts).

``ray.init`` has no options for these, so the head node is Ray's own ``Node`` with those
starts left out, swapped in for the one call (Ray's private API: if it moved, the
plain start). ``cluster.dashboard=true`` keeps Ray's full start, and so does the second try
when a lean start failed; a cluster is never touched.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import ray

LEAN_AGENT = str(Path(__file__).with_name("lean_agent.py"))  # the agents' stand-ins


# A raylet connects to its own object store, a worker to its raylet, over a local socket and
# retries after raylet_client_connect_timeout_milliseconds when it is not listening yet: 1 s
# by default, which 1 start in 5 or 6 of a private Ray here waited in full (its object store's
# thread not yet up). Retried every 50 ms instead, as patiently as Ray's 10 x 1 s.
CONNECT_RETRY = {"raylet_client_connect_timeout_milliseconds": 50,
                 "raylet_client_num_connect_attempts": 200}


def system_config(dashboard: bool) -> dict[str, Any]:
    """A private local Ray's _system_config: no task workers started ahead (the sweep's
    actors then start as processes of their own: ray.init 3.9-4.0 s instead of 4.5-4.6, the
    two actors ready 0.9 s after it instead of 0.3-0.5, about the same in all), and, without
    the dashboard to show them, no metrics collected. Measured here with two idle actors:
    0.86-1.02 CPU-s per 20 s in Ray's processes, against 1.0-1.2 with Ray's defaults."""
    config: dict[str, Any] = {"enable_worker_prestart": False,
                              "prestart_worker_first_driver": False,
                              **CONNECT_RETRY}
    if not dashboard:
        config["enable_metrics_collection"] = False
    return config


def lean_node_class(runtime_envs: bool = False) -> type | None:
    """Ray's head ``Node`` without the autoscaler's monitor, the log monitor and the API
    server, its raylet's agents stand-ins (Ray's runtime env agent if ``runtime_envs``);
    None if Ray's private API is not what this was written against."""
    node_module = getattr(getattr(ray, "_private", None), "node", None)
    node = getattr(node_module, "Node", None)
    if not isinstance(node, type) or not callable(getattr(node, "start_api_server", None)):
        return None

    class LeanHead(node):
        def __init__(self, ray_params, *args, head: bool = False, **kwargs):
            if head and all(hasattr(ray_params, name)
                            for name in ("no_monitor", "include_log_monitor")):
                ray_params.no_monitor = True  # a fixed-size Ray: nothing to autoscale
                ray_params.include_log_monitor = False  # actors' output stays in the logs
            super().__init__(ray_params, *args, head=head, **kwargs)

        def start_api_server(self, **_: Any) -> None:
            """No dashboard: nothing to serve (Ray's usage statistics are not sent)."""

        def start_raylet(self, *args: Any, **kwargs: Any) -> None:
            with _lean_agents(runtime_envs):
                super().start_raylet(*args, **kwargs)

        def start_ray_processes(self) -> None:
            super().start_ray_processes()
            await_registration(self)

    LeanHead.__name__ = LeanHead.__qualname__ = "LeanHead"
    return LeanHead


@contextlib.contextmanager
def _lean_agents(runtime_envs: bool = False) -> Iterator[None]:
    """While this lasts, Ray's test for the dashboard's packages
    (``get_dashboard_dependency_error``) says they are missing, without importing them, and
    the raylet's agents are LEAN_AGENT's stand-ins."""
    utils = ray._private.utils
    plain = getattr(utils, "get_dashboard_dependency_error", None)
    if plain is None:  # Ray's private API moved: its own choice
        yield
        return
    utils.get_dashboard_dependency_error = lambda: ImportError("a lean head: no dashboard")
    try:
        with _agent_launched_lean(runtime_envs):
            yield
    finally:
        utils.get_dashboard_dependency_error = plain


def _stand_ins(runtime_envs: bool) -> dict[str, list[str]] | None:
    """The lean agents' arguments by Ray's process type: the kind of stand-in and the ports
    it writes (jobs/run/lean_agent.py); None if Ray's private API moved. Ray's own runtime
    env agent stays when the actors ask for runtime environments (``runtime_envs``)."""
    constants, raylet = getattr(ray._private.services, "ray_constants", None), ray._raylet
    try:
        stand_ins = {constants.PROCESS_TYPE_DASHBOARD_AGENT: ["dashboard", ",".join([
            raylet.METRICS_AGENT_PORT_NAME, raylet.METRICS_EXPORT_PORT_NAME,
            raylet.DASHBOARD_AGENT_LISTEN_PORT_NAME])]}
        if not runtime_envs:
            stand_ins[constants.PROCESS_TYPE_RUNTIME_ENV_AGENT] = [
                "runtime_env", raylet.RUNTIME_ENV_AGENT_PORT_NAME]
    except AttributeError:
        return None
    return stand_ins


@contextlib.contextmanager
def _agent_launched_lean(runtime_envs: bool = False) -> Iterator[None]:
    """While this lasts, the raylet's agents are the stand-ins of LEAN_AGENT: each one's
    command is ``python -u LEAN_AGENT <kind> <ports> <Ray's agent script> ...``. Ray's command
    builder (``_build_python_executable_command_memory_profileable``) gives the agent's
    interpreter; an agent whose command asks for more than the plain interpreter (a memory
    profiler) stays Ray's own, and so do both if Ray's private API moved."""
    services = ray._private.services
    build = "_build_python_executable_command_memory_profileable"
    plain = getattr(services, build, None)
    stand_ins = _stand_ins(runtime_envs)
    if plain is None or stand_ins is None:
        yield
        return

    def command(component: str, *args: Any, **kwargs: Any) -> list[str]:
        built = plain(component, *args, **kwargs)
        if component in stand_ins and built in ([sys.executable], [sys.executable, "-u"]):
            return [sys.executable, "-u", LEAN_AGENT, *stand_ins[component]]
        return built

    setattr(services, build, command)
    try:
        yield
    finally:
        setattr(services, build, plain)


# what gives a driver's job a runtime env without the sweep asking for one (Ray's
# RAY_RUNTIME_ENV_HOOK, and the job config a job submission passes)
RUNTIME_ENV_VARIABLES = ("RAY_RUNTIME_ENV_HOOK", "RAY_JOB_CONFIG_JSON_ENV_VAR")


def job_runtime_env() -> bool:
    """Whether Ray gives this driver's job a runtime env of its own: a runtime env hook or a
    job submission's config (RUNTIME_ENV_VARIABLES), or a driver run by ``uv run`` (Ray then
    ships the uv environment to the workers). True if Ray's private API moved: Ray's own
    runtime env agent is never wrong."""
    if any(os.environ.get(name) for name in RUNTIME_ENV_VARIABLES):
        return True
    try:
        if not ray._private.ray_constants.RAY_ENABLE_UV_RUN_RUNTIME_ENV:
            return False
        from ray._private.runtime_env.uv_runtime_env_hook import _get_uv_run_cmdline

        return bool(_get_uv_run_cmdline())
    except Exception:  # noqa: BLE001 - private API
        return True

REGISTER_POLL_S = 0.02  # how often the GCS is asked whether the new raylet has registered
REGISTER_WAIT_S = 30.0  # Ray's own bound (raylet_start_wait_time_s) on that wait


def await_registration(node, poll_s: float = REGISTER_POLL_S,
                       wait_s: float = REGISTER_WAIT_S) -> None:
    """Return once ``node``'s raylet is an alive node in the GCS, so that Ray's own check,
    which comes next and polls once a second, finds it at once; raise RuntimeError if the
    raylet exits first. Anything unexpected (Ray's private API moved, the GCS does not
    answer) returns: Ray's own wait then decides, as without this."""
    try:
        client, node_id = node.get_gcs_client(), node.node_id
        raylet = node.all_processes["raylet"][0].process
    except Exception:  # noqa: BLE001 - private API: fall back to Ray's own wait
        return
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        try:
            nodes = client.get_all_node_info(timeout=1)
        except Exception:  # noqa: BLE001
            return
        if any(info.node_id.hex() == node_id and info.state == type(info).ALIVE
               for info in nodes.values()):
            return
        code = raylet.poll()
        if code is not None:
            raise RuntimeError(f"the raylet exited with code {code} during startup")
        time.sleep(poll_s)


@contextlib.contextmanager
def lean_head(dashboard: bool, runtime_envs: bool = False) -> Iterator[bool]:
    """While this lasts, ``ray.init(address="local")`` starts a lean head (see the module);
    yields whether it does (no: the dashboard is wanted, or Ray's private API moved). With
    ``runtime_envs`` (the actors ask for one), or a runtime env that Ray gives the job itself
    (job_runtime_env), its runtime env agent is Ray's own."""
    lean = None if dashboard else lean_node_class(runtime_envs or job_runtime_env())
    if lean is None:
        yield False
        return
    node_module = ray._private.node
    plain = node_module.Node
    node_module.Node = lean
    try:
        yield True
    finally:
        node_module.Node = plain
