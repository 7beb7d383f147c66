"""Running a plan on Ray: the cluster connection, the actor pool, and the driver's loop.

The driver keeps every actor fed with at most ``inflight_per_worker`` runs (backpressure: a
queued run per actor hides the round trip, a long queue would hide nothing and make an
interrupted sweep lose more), and it is the only process that writes to MLflow: a result is
spooled, the actor gets its next run, and only then is the result logged, so logging overlaps
the actors' computing. A run that raises is retried, then recorded FAILED; a dead actor is
replaced and its runs redone; SIGINT/SIGTERM stops dispatching, records what already
finished, marks what was in flight KILLED and returns.

Before a point is started its child run is created and checked as a lease (``Tracker.holder``):
if another driver running an overlapping grid holds the point, our lease is withdrawn and the
point waits; it is counted as done elsewhere once that run FINISHED, and taken back if the
other driver dies or gives up. So two drivers on one grid leave one FINISHED run per point.

Runs are dispatched longest first (``run_cost``), so the sweep does not end with one actor
busy on a long run and the others idle. An actor is placed (its process is up: what
``cluster.start_timeout_s`` bounds) and then warms its kernels in a call of its own, which has
no timeout: a compile that fails is a SetupError, never a timeout. A local Ray whose raylet
exits is noticed within a second (``RayCluster.check``), started once more, and if it dies
again the sweep stops with Ray's own cause and the log to read.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import os
import re
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import ray
from tqdm import tqdm

try:  # Ray's private helper (it may move): where a local Ray keeps its sessions
    from ray._common.utils import get_default_ray_temp_dir
except ImportError:
    get_default_ray_temp_dir = None
try:  # Ray's private GCS client (it may move): without it ray.init has to tell
    import grpc
    from ray.core.generated import gcs_service_pb2, gcs_service_pb2_grpc
except ImportError:
    grpc = None

import jobs
from jobs import vocab
from jobs.errors import SetupError, UserError
from jobs.run import local_ray

if TYPE_CHECKING:  # types only: the driver (jobs.run.sweep) hands them in
    from jobs.run.grid import ClusterOptions, RunSpec
    from jobs.run.spool import Spool
    from jobs.run.tracking import Tracker
import qlambda
from qlambda import KernelCompileError

WAIT_S = 0.25  # the loop's tick: how fast it notices a signal with nothing finishing
DEFERRED_POLL_S = 1.0  # how often points another driver holds are looked at again
RIVALS_POLL_S = 2.0  # how often a driver alone looks for another sweep on its experiment
RESTARTS = 1  # a local Ray that fails to start, or dies, is started once more
NODE_POLL_S = 1.0  # how often Ray is asked whether the local node lives (no raylet to watch)
WARM_NOTICE_S = 2.0  # a first warm-up longer than this is announced (the workers compile)


def say(message: str, end: str = "\n") -> None:
    """A progress line on stderr (the sweep's stdout is its report)."""
    print(message, end=end, file=sys.stderr, flush=True)


# --- the cluster -------------------------------------------------------------------------
class RayCluster:
    """ray.init for the sweep, or the Ray already initialized by the caller (tests, notebooks).

    A local Ray is watched: ``check`` raises RayDied within a second of its raylet exiting,
    and ``restart`` starts a fresh one (the sweep does it once, RESTARTS)."""

    def __init__(self, opts: ClusterOptions):
        self.opts = opts
        self.owned = False
        self.start_seconds = 0.0
        self.restarts = 0
        self.logs: Path | None = None  # the local Ray's log folder
        self._raylet = None  # the local raylet's process (a Popen), when this process has it
        self._node_id: str | None = None
        self._polled = float("-inf")
        self._stopping: threading.Thread | None = None  # Ray's shutdown, in the background

    def __enter__(self) -> RayCluster:
        started = time.perf_counter()
        if not ray.is_initialized():
            self._connect()
            self.owned = True
        self._watch()
        self.start_seconds = time.perf_counter() - started
        return self

    def _connect(self) -> None:
        opts = self.opts
        if opts.is_local:
            self._start_local()
            return
        probe_address(opts.address, opts.connect_timeout_s)
        try:
            ray.init(address=opts.address, logging_level=logging.WARNING, log_to_driver=True,
                     runtime_env=shipped_code(opts.ship_code))
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            raise UserError(f"cluster.address={opts.address}: cannot join the Ray cluster "
                            f"({type(exc).__name__}: {_first_line(exc)})") from exc

    def _start_local(self) -> None:
        """ray.init of a private local Ray, tried once more if it fails (it sometimes does on
        a loaded machine: "The current node timed out during startup"), then with Ray's own
        full start (jobs.run.local_ray: the lean head leans on Ray's private API)."""
        opts = self.opts
        for attempt in range(1 + RESTARTS):
            try:
                with local_ray.lean_head(opts.dashboard or attempt > 0,
                                         runtime_envs=opts.ship_code) as lean:
                    ray.init(address="local", num_cpus=opts.num_cpus or os.cpu_count() or 1,
                             include_dashboard=opts.dashboard, logging_level=logging.WARNING,
                             log_to_driver=not lean, runtime_env=shipped_code(opts.ship_code),
                             _system_config=local_ray.system_config(opts.dashboard))
                return
            except Exception as exc:  # noqa: BLE001 - Ray raises bare Exceptions here
                cause = f"{type(exc).__name__}: {_first_line(exc)}"
                with contextlib.suppress(Exception):
                    ray.shutdown()
                if attempt == RESTARTS:
                    raise SetupError(
                        f"the local Ray did not start, twice ({cause}); read the logs in "
                        f"{session_logs()} (raylet.out, gcs_server.out)") from exc
                say(f"the local Ray did not start ({cause}); starting it once more")

    def _watch(self) -> None:
        """Note what ``check`` watches: the raylet process (if this process started it) or
        the node, and the log folder."""
        self._raylet, self.logs, self._node_id = None, None, None
        if not self.opts.is_local:
            return
        node = getattr(ray._private.worker, "_global_node", None)  # Ray's private API: guarded
        with contextlib.suppress(Exception):
            self.logs = Path(node.get_logs_dir_path())
        with contextlib.suppress(Exception):
            self._raylet = node.all_processes["raylet"][0].process
        with contextlib.suppress(Exception):
            self._node_id = ray.get_runtime_context().get_node_id()

    def check(self) -> None:
        """Raise RayDied if the local Ray's raylet has exited (a cluster: never)."""
        if not self.opts.is_local or not ray.is_initialized():
            return
        cause, killed = None, False
        if self._raylet is not None:
            code = self._raylet.poll()
            if code is not None:
                cause = f"its raylet (pid {self._raylet.pid}) {_exit_status(code)}"
                killed = code < 0 and -code != signal.SIGABRT
        elif self._node_id and time.monotonic() - self._polled >= NODE_POLL_S:
            self._polled = time.monotonic()
            with contextlib.suppress(Exception):  # a GCS that does not answer: ray.wait tells
                alive = {n["NodeID"]: n["Alive"] for n in ray.nodes()}
                if not alive.get(self._node_id, True):
                    cause = "Ray marked the local node dead"
        if cause is not None:
            raise RayDied(cause, self.logs, self.restarts, killed)

    def processes(self) -> dict[int, float]:
        """CPU seconds so far of every process of the local Ray this process started: its
        node's (raylet, GCS, log monitor, ...) and the raylet's children (its agents, and
        the workers: the actors). {} on a cluster, or without Linux's /proc."""
        if self._raylet is None:
            return {}
        table = _process_table()
        node = getattr(ray._private.worker, "_global_node", None)
        pids = {info.process.pid for infos in getattr(node, "all_processes", {}).values()
                for info in infos}
        pids |= {pid for pid, (ppid, _) in table.items() if ppid == self._raylet.pid}
        return {pid: table[pid][1] for pid in pids if pid in table}

    def restart(self) -> None:
        """A fresh local Ray in place of the one that died."""
        self.restarts += 1
        started = time.perf_counter()
        with contextlib.suppress(Exception):
            ray.shutdown()
        self._start_local()
        self._watch()
        self.start_seconds += time.perf_counter() - started

    def workers(self) -> int:
        """Actors to start: cluster.num_workers, else one per CPU Ray knows of."""
        if self.opts.num_workers:
            return self.opts.num_workers
        return max(1, int(ray.cluster_resources().get("CPU", 1)))

    def __exit__(self, exc_type, *exc: Any) -> None:
        if not self.owned:
            return
        if exc_type is not None:
            ray.shutdown()
            return
        # a second of Ray's shutdown is waiting for its processes to exit: that goes on while
        # the sweep builds its report (the report needs no Ray); wait_stopped() joins it
        self._stopping = threading.Thread(target=ray.shutdown, name="ray-shutdown")
        self._stopping.start()

    def wait_stopped(self) -> None:
        """Wait for the shutdown __exit__ started in the background (if any)."""
        stopping, self._stopping = self._stopping, None
        if stopping is not None:
            stopping.join()


def shipped_code(ship_code: bool) -> dict[str, Any] | None:
    """The job's runtime env with ``cluster.ship_code=true``: the qlambda and jobs packages'
    folders as py_modules, uploaded by ``ray.init`` to every worker of the job (Ray 2.61
    takes local folders at the job level only, not in an actor's options)."""
    if not ship_code:
        return None
    return {"py_modules": [os.path.dirname(package.__file__) for package in (qlambda, jobs)]}


class RayDied(SetupError):
    """The local Ray's raylet exited: the message says how, Ray's own account of why (the
    last error in its log) and the log to read."""

    def __init__(self, cause: str, logs: Path | None, restarts: int = 0,
                 killed: bool = False):
        """``killed``: by a signal other than an abort, so its log's errors are not why."""
        self.cause, self.logs = cause, logs
        log = logs / "raylet.out" if logs else session_logs() / "raylet.out"
        told = raylet_error(log, fatal_only=killed)
        agent = re.search(r"agent_name = (\w+)", told or "")  # the raylet follows its agents
        read = f"{log} and {log.parent / agent.group(1)}.log" if agent else str(log)
        again = " again, after a restart" if restarts else ""
        super().__init__(f"the local Ray died{again}: {cause}"
                         f"{f' ({told})' if told else ''}; read {read}")


def _ray_temp_dir() -> Path:
    if get_default_ray_temp_dir is None:
        base = os.environ.get("RAY_TMPDIR") or os.environ.get("TMPDIR") or "/tmp"
        return Path(base) / "ray"
    return Path(get_default_ray_temp_dir())


def session_logs() -> Path:
    """The log folder of the local Ray this process started last: Ray names a session after
    the pid of the process that starts it (else the temp dir's session_latest)."""
    temp = _ray_temp_dir()
    mine = sorted(temp.glob(f"session_*_{os.getpid()}"), key=lambda p: p.stat().st_mtime)
    return (mine[-1] if mine else temp / "session_latest") / "logs"


_LOG_LINE = re.compile(r"^\[[^\]]* ([EF]) \d+ \d+\]\s*(?:\(raylet\)\s*)?(.*)$")


def raylet_error(log: Path, fatal_only: bool = False) -> str | None:
    """Ray's own account of why its raylet stopped: the last fatal line of its log, else
    (unless ``fatal_only``) the last error line; None: nothing of the kind."""
    try:
        with open(log, "rb") as handle:
            handle.seek(0, os.SEEK_END)
            handle.seek(max(0, handle.tell() - 65536))
            lines = handle.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    found = {}
    for line in lines:
        match = _LOG_LINE.match(line)
        if match:
            found[match.group(1)] = match.group(2).strip()
    return found.get("F") or (None if fatal_only else found.get("E"))


def _exit_status(code: int) -> str:
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"was killed by {signal.Signals(-code).name}"
        return f"was killed by signal {-code}"
    return f"exited with code {code}"


def probe_address(address: str, timeout_s: float) -> None:
    """A host:port (or ray://host:port) that does not accept a TCP connection in time is
    reported at once; ray.init would wait for a long time before failing."""
    if address == "auto":
        return
    hostport = address[len("ray://"):] if address.startswith("ray://") else address
    host, _, port = hostport.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except (OSError, ValueError) as exc:
        raise UserError(f"cluster.address={address}: the cluster does not answer "
                        f"({exc.__class__.__name__}: {exc})") from exc
    if not address.startswith("ray://"):
        _probe_gcs(address, hostport, timeout_s)


def _probe_gcs(address: str, hostport: str, timeout_s: float) -> None:
    """Ask the GCS for its cluster id: a port that accepts TCP (a proxy, another service)
    but is no Ray head would otherwise keep ray.init retrying, and printing, for a minute."""
    if grpc is None:  # Ray's private modules moved: ray.init will have to tell
        return
    channel = grpc.insecure_channel(hostport)
    try:
        stub = gcs_service_pb2_grpc.NodeInfoGcsServiceStub(channel)
        stub.GetClusterId(gcs_service_pb2.GetClusterIdRequest(), timeout=timeout_s)
    except grpc.RpcError as exc:
        code = exc.code()
        if code == grpc.StatusCode.UNAUTHENTICATED:
            return  # a Ray GCS with token auth: it answered
        if code == grpc.StatusCode.DEADLINE_EXCEEDED:
            raise UserError(f"cluster.address={address}: the cluster does not answer (no "
                            f"reply within cluster.connect_timeout_s={timeout_s:g} s)") from None
        raise UserError(f"cluster.address={address}: the cluster does not answer as a Ray "
                        f"head ({code.name})") from None
    finally:
        channel.close()


# --- the actor pool -------------------------------------------------------------------------
@dataclass(eq=False)  # slots are compared by identity: a replaced actor is another slot
class Slot:
    handle: Any
    placed_ref: Any  # ready(): the actor's process is up
    ready_ref: Any  # warm(): its kernels are loaded (compiled by the first actor of a node)
    placed: bool = False
    ready: bool = False
    inflight: int = 0
    pid: int | None = None  # the actor's process, once placed


_SHARED: dict[str, Any] = {}  # the one pool kept warm between sweeps in a caller's Ray
Check = Callable[[], None]


class WorkerPool:
    def __init__(self, actor_cls: Any, size: int, learners: list | tuple = ()):
        self.actor_cls = actor_cls
        self.learners = list(learners)  # (name, options) whose kernels each actor warms
        self.slots = [self._spawn() for _ in range(size)]
        self.replaced = 0
        self.alive = True
        self.shared_key: Any = None
        self.ready_seconds = 0.0  # the wait for the first warm actor (not overlapped)
        self.warm_seconds = 0.0  # of which the wait for its kernels, once it was placed

    @classmethod
    def acquire(cls, key: Any, make_actor_cls, size: int, shared: bool = False,
                learners: list | tuple = ()) -> WorkerPool:
        """A pool of ``size`` actors warming the kernels of ``learners``. ``shared`` (Ray
        belongs to the caller: tests, notebooks): reuse the warm pool of the previous sweep
        if it has the same worker class and size, so a second sweep does not start its
        actors again; its actors warm this sweep's learners (nothing to do if they are the
        previous sweep's). At most one pool is kept: its actors hold CPUs."""
        # the driver's node id changes with every ray.init: a pool never outlives its Ray
        key = (key, size, ray.get_runtime_context().get_node_id())
        old = _SHARED.get("pool")
        if shared and old is not None and old.alive and old.shared_key == key:
            old.learners = list(learners)
            for slot in old.slots:
                slot.inflight = 0
                slot.ready, slot.ready_ref = False, slot.handle.warm.remote(old.learners)
            return old
        if old is not None:
            old.shutdown()
            _SHARED.clear()
        pool = cls(make_actor_cls(), size, learners)
        if shared:
            pool.shared_key = key
            _SHARED["pool"] = pool
        return pool

    def release(self) -> None:
        """After a sweep: a shared pool stays warm, any other is shut down."""
        if self.shared_key is None or not self.alive:
            self.shutdown()

    def _spawn(self) -> Slot:
        handle = self.actor_cls.remote()
        # two calls, run in order by the actor: its placement is timed, its warm-up is not
        return Slot(handle, handle.ready.remote(), handle.warm.remote(self.learners))

    def replace(self, slot: Slot) -> Slot:
        try:
            ray.kill(slot.handle, no_restart=True)
        except Exception:  # noqa: BLE001 - it is gone already
            pass
        new = self._spawn()
        self.slots[self.slots.index(slot)] = new
        self.replaced += 1
        return new

    def starting(self) -> dict[Any, Slot]:
        """The warm-ups still under way, by their refs."""
        return {s.ready_ref: s for s in self.slots if not s.ready}

    def wait_first_ready(self, timeout_s: float, check: Check | None = None,
                         loading: bool = False) -> None:
        """Block until one actor is placed (within ``timeout_s``: a cluster without room
        fails here, before the parent run exists), then until one has warmed its kernels
        (no timeout: a compile takes what it takes, and one that fails raises SetupError).
        ``check`` is called at least every second (RayCluster.check: a dead local Ray).
        ``loading``: the driver compiled the kernels, the actors only load them."""
        check = check or (lambda: None)
        started = time.monotonic()
        deadline = started + timeout_s
        while not any(s.placed for s in self.slots):
            check()
            left = deadline - time.monotonic()
            if left <= 0:
                raise UserError(f"no Ray worker started within cluster.start_timeout_s="
                                f"{timeout_s:g} s (does the cluster have a free CPU?)")
            pending = {s.placed_ref: s for s in self.slots if not s.placed}
            done, _ = ray.wait(list(pending), num_returns=1, timeout=min(1.0, left))
            for ref in done:
                self.mark_placed(pending[ref])
        placed, noticed = time.monotonic(), False
        while len(self.starting()) == len(self.slots):
            check()
            pending = self.starting()
            done, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in done:
                self.mark_ready(pending[ref])
            if not noticed and time.monotonic() - placed >= WARM_NOTICE_S \
                    and len(self.starting()) == len(self.slots):
                say("workers loading kernels ..." if loading else
                    "workers compiling kernels (once per code version and node; the other "
                    "workers wait, then load them) ...", end="")
                noticed = True
        self.warm_seconds = time.monotonic() - placed
        self.ready_seconds = time.monotonic() - started
        if noticed:
            say(f" {self.warm_seconds:.0f} s")

    def mark_placed(self, slot: Slot) -> None:
        try:
            identity = ray.get(slot.placed_ref)  # raises if the actor died starting
        except ray.exceptions.RayError as exc:
            self._replace_bounded(slot, exc)
            return
        slot.placed, slot.pid = True, identity.get("pid")

    def mark_ready(self, slot: Slot) -> bool:
        """True if the actor warmed up; False if it died (it is replaced). A warm-up that
        raised (a kernel numba cannot compile, a node without qlambda) is a SetupError: it
        would fail the same way on every actor."""
        try:
            ray.get(slot.ready_ref)
        except ray.exceptions.RayTaskError as exc:
            cause = getattr(exc, "cause", None) or exc
            if isinstance(cause, KernelCompileError) or isinstance(exc, KernelCompileError):
                raise SetupError(_first_line(cause)) from None
            raise SetupError(f"a worker could not load the kernels: {type(cause).__name__}: "
                             f"{_first_line(cause)}") from None
        except ray.exceptions.RayError as exc:
            self._replace_bounded(slot, exc)
            return False
        if not slot.placed:
            self.mark_placed(slot)  # done already: the actor ran its calls in order
        slot.ready = True
        return True

    def _replace_bounded(self, slot: Slot, error: Exception) -> None:
        if self.replaced > 3 * len(self.slots) + 3:
            raise error
        self.replace(slot)

    def idle_slot(self, cap: int) -> Slot | None:
        free = [s for s in self.slots if s.ready and s.inflight < cap]
        return min(free, key=lambda s: s.inflight) if free else None

    def shutdown(self) -> None:
        self.alive = False
        if _SHARED.get("pool") is self:
            _SHARED.clear()
        if not ray.is_initialized():
            return
        for slot in self.slots:
            try:
                ray.kill(slot.handle, no_restart=True)
            except Exception:  # noqa: BLE001
                pass


class Workers:
    """The sweep's pool on its cluster: started, its first actor warm, and, if the local Ray
    dies under it, started afresh once on a fresh Ray (``restart``)."""

    def __init__(self, cluster: RayCluster, make_pool: Callable[[], WorkerPool],
                 timeout_s: float):
        self.cluster, self.make_pool, self.timeout_s = cluster, make_pool, timeout_s
        self.loading = cluster.opts.is_local  # the driver compiled: the actors load
        self.pool = make_pool()

    def wait_first_ready(self) -> WorkerPool:
        try:
            self.pool.wait_first_ready(self.timeout_s, self.cluster.check, self.loading)
        except RayDied as died:
            return self.restart(died)
        return self.pool

    def restart(self, died: RayDied) -> WorkerPool:
        """A fresh Ray and pool after ``died`` (once; a Ray of the caller's is not ours to
        restart): raises it when that is not allowed, or RayDied again if it dies again."""
        if not self.cluster.owned or self.cluster.restarts >= RESTARTS:
            raise died
        say(f"{died}; starting it once more")
        self.pool.shutdown()
        self.cluster.restart()
        self.pool = self.make_pool()
        self.pool.wait_first_ready(self.timeout_s, self.cluster.check, self.loading)
        return self.pool


# --- one sweep's loop --------------------------------------------------------------------------
TRACED_STEPS_MAX = 100  # PW's traced SAPs counted at most this many steps back
LAZY = ("fast", "watkins", "sarsa", "true_online_sarsa")  # O(|A|) a step: Fast Q(lambda)'s cost


def run_cost(spec: RunSpec) -> float:
    """A run's expected CPU in steps of Q-learning, to dispatch the longest runs first.

    Per step: Q-learning 1; Fast Q(lambda) and the lazy learners beyond the paper 2 (about
    the same at every lambda: Table 1, jobs.bench --beyond);
    PW Q(lambda) 1 + n / 4, with n the steps a trace takes to decay by gamma lambda below
    the cutoff (at most TRACED_STEPS_MAX; a maze walk revisits its SAPs, so the traced ones
    stop growing); naive Q(lambda) 1 + every SAP / 30. Measured (Table 1, 5M steps): Q
    0.08 s, Fast 0.15 s, PW at lambda 0.5 0.2 s, 0.9 0.75 s, 0.99 2.3 s; the model gives
    1, 2, 2.6, 11 and 26 times Q."""
    gamma_lambda = spec.gamma * spec.lam
    if spec.algorithm == "q" or gamma_lambda <= 0.0:
        per_step = 1.0
    elif spec.algorithm in LAZY:
        per_step = 2.0
    elif spec.algorithm == "pw":
        cutoff = spec.option("cutoff")
        traced = (math.log(cutoff) / math.log(gamma_lambda)
                  if 0.0 < cutoff < 1.0 and gamma_lambda < 1.0 else TRACED_STEPS_MAX)
        per_step = 1.0 + min(traced, TRACED_STEPS_MAX) / 4
    else:
        per_step = 1.0 + 4 * spec.maze_size ** 2 / 30
    return spec.steps * per_step


@dataclass
class Task:
    spec: RunSpec
    run_id: str | None = None
    attempts: int = 0
    spec_dict: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.spec_dict = self.spec_dict or self.spec.to_dict()

    @property
    def key(self) -> str:
        return self.spec.key


@dataclass
class Outcome:
    runs: dict[str, dict[str, Any]] = field(default_factory=dict)  # key -> run_id, status
    finished: int = 0
    failed: list[str] = field(default_factory=list)  # "label (key): error"
    killed: int = 0
    elsewhere: int = 0  # points another driver ran meanwhile (its FINISHED run counts)
    retries: int = 0
    worker_deaths: int = 0
    cpu_seconds: float = 0.0
    run_phase_s: float = 0.0  # from the first run handed to an actor to the last recorded
    run_phase_began: float = math.nan  # its start, a time.perf_counter() (NaN: none)
    driver_cpu_s: float = 0.0  # the driver's own CPU seconds over the run phase
    machine_cpu_s: float = 0.0  # CPU seconds the whole machine was busy in it (NaN: no /proc)
    actors_cpu_s: float = 0.0  # of which the local actors' processes (runs and around them)
    ray_cpu_s: float = 0.0  # and the local Ray's own processes (raylet, GCS, agents, ...)
    ray_restarts: int = 0
    signal: int | None = None


class Progress:
    """A tqdm bar on a terminal; elsewhere (CI, nightly logs) a line every 30 s."""

    def __init__(self, total: int, stream=None):
        self.stream = stream or sys.stderr
        self.total, self.started = total, time.monotonic()
        self.last_line = self.started
        self.bar = None
        if total and self.stream.isatty():
            self.bar = tqdm(total=total, unit="run", file=self.stream, dynamic_ncols=True,
                            smoothing=0.05, desc="sweep")

    def update(self, done: int, running: int, failed: int) -> None:
        if self.bar is not None:
            self.bar.update(done - self.bar.n)
            self.bar.set_postfix_str(f"running={running} failed={failed}", refresh=False)
        elif time.monotonic() - self.last_line >= 30 and self.total:
            elapsed = time.monotonic() - self.started
            eta = elapsed / done * (self.total - done) if done else float("nan")
            print(f"sweep: {done}/{self.total} done, {running} running, {failed} failed, "
                  f"{elapsed:.0f} s elapsed, ETA {eta:.0f} s", file=self.stream, flush=True)
            self.last_line = time.monotonic()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


class Executor:
    def __init__(self, *, pool: WorkerPool, tracker: Tracker, parent_id: str,
                 child_tags: dict[str, str], spool: Spool, max_retries: int,
                 inflight_per_worker: int, progress: Progress | None = None,
                 rerun: bool = False, check: Check | None = None,
                 restart: Callable[[RayDied], WorkerPool] | None = None,
                 processes: Callable[[], dict[int, float]] | None = None):
        """``check`` raises RayDied if the local Ray died (called every tick); ``restart``
        then gives a fresh pool on a fresh Ray (once), or raises. ``processes`` gives the
        local Ray's processes' CPU seconds (RayCluster.processes), for the run phase's
        account (Outcome)."""
        self.pool, self.tracker, self.parent_id = pool, tracker, parent_id
        self.check, self.restart = check or (lambda: None), restart
        self.child_tags, self.spool = child_tags, spool
        self.max_attempts = 1 + max_retries
        self.cap = inflight_per_worker
        self.progress = progress
        # rerun=true: FINISHED runs older than this sweep are redone, not deferred to
        self.since_ms = tracker.parent_started_ms if rerun else 0
        self.queue: collections.deque[Task] = collections.deque()
        self.inflight: dict[Any, tuple[Task, Slot]] = {}
        self.open: dict[str, Task] = {}  # child runs created and not yet terminal
        self.deferred: dict[str, tuple[Task, str]] = {}  # key -> (task, run id of the holder)
        self.out = Outcome()
        self._signal: int | None = None
        self._polled = self._beat = time.monotonic()
        self.concurrent = False  # another sweep is (or was) at work: check every lease
        self._rivals_polled = float("-inf")
        self.phase = RunPhase(processes)

    # --- signals: the first stops the sweep cleanly, a second one forces it ------------
    def _on_signal(self, signum: int, frame: Any) -> None:
        if self._signal is not None:
            raise KeyboardInterrupt
        self._signal = signum

    def _install_signals(self) -> dict[int, Any]:
        if threading.current_thread() is not threading.main_thread():
            return {}
        return {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}

    # --- the loop -------------------------------------------------------------------------
    def run(self, specs: list[RunSpec]) -> Outcome:
        # the longest runs first: the last to finish are then the shortest, and no actor
        # idles at the end while another finishes a long one (ties keep the grid's order)
        self.queue.extend(Task(s) for s in sorted(specs, key=run_cost, reverse=True))
        previous = self._install_signals()
        try:
            if self._poll_rivals():
                # a newcomer: wait until every running driver has seen our parent run (they
                # poll every RIVALS_POLL_S), so any lease they took unchecked is older than
                # ours and our checks find it
                time.sleep(RIVALS_POLL_S + 1.0)
            while (self.queue or self.inflight or self.deferred) and self._signal is None:
                try:
                    self._step()
                except RayDied as died:
                    self._recover(died)
            if self._signal is not None:
                self._stop()
        except BaseException:
            self._abandon()
            raise
        finally:
            self.phase.end(self.out, {s.pid for s in self.pool.slots if s.pid})
            for signum, handler in previous.items():
                signal.signal(signum, handler)
            self.spool.close()
            if self.progress:
                self.progress.close()
        self.out.signal = self._signal
        return self.out

    def _step(self) -> None:
        """Dispatch, wait a tick (in ray.wait: the driver sleeps) for a result or an actor
        warming up, record what arrived."""
        self._dispatch()
        starting = self.pool.starting()
        refs = list(self.inflight) + list(starting)
        if refs:
            done, _ = ray.wait(refs, num_returns=1, timeout=WAIT_S)
        else:  # only points another driver holds are left: wait for it
            done = []
            time.sleep(WAIT_S)
        for ref in done:
            if ref in starting:
                self.pool.mark_ready(starting[ref])
            else:
                self._collect(ref)
        self.check()
        self._tick()

    def _recover(self, died: RayDied) -> None:
        """The local Ray died mid-sweep: a fresh Ray and pool (once, ``restart``), and the
        runs that were on the dead one go first (their attempts not counted)."""
        if self.restart is None:
            raise died
        lost = [task for task, _ in self.inflight.values()]
        self.inflight.clear()
        self.pool = self.restart(died)
        self.restart = None
        self.out.ray_restarts += 1
        for task in lost:
            task.attempts -= 1
            self.queue.appendleft(task)

    def _tick(self) -> None:
        now = time.monotonic()
        if self.deferred and now - self._polled >= DEFERRED_POLL_S:
            self._polled = now
            self._poll_deferred()
        if now - self._beat >= vocab.HEARTBEAT_S:
            self._beat = now
            self.tracker.heartbeat(self.parent_id)
        if self.progress:
            self.progress.update(self.out.finished + len(self.out.failed) + self.out.elsewhere,
                                 len(self.inflight), len(self.out.failed))

    def _poll_rivals(self) -> bool:
        """Look for another sweep on the experiment (at most every RIVALS_POLL_S); once one
        is seen, every lease of this sweep is checked."""
        if not self.concurrent and time.monotonic() - self._rivals_polled >= RIVALS_POLL_S:
            self._rivals_polled = time.monotonic()
            self.concurrent = self.tracker.rivals(self.parent_id)
        return self.concurrent

    def _lease(self, task: Task) -> bool:
        """Create the point's child run; False if another driver holds the point (our lease
        is withdrawn, and the point waits in ``deferred`` or is done already)."""
        concurrent = self._poll_rivals()  # before creating: a lease unchecked is older
        run_id = self.tracker.start_child(task.spec, self.parent_id, self.child_tags)
        holder = (self.tracker.holder(task.spec, run_id, self.parent_id, self.since_ms)
                  if concurrent else None)
        if holder is None:
            task.run_id = run_id
            self.open[task.key] = task
            return True
        self.tracker.withdraw(run_id)
        if holder.info.status == vocab.FINISHED:
            self._elsewhere(task, holder.info.run_id)
        else:
            self.deferred[task.key] = (task, holder.info.run_id)
        return False

    def _elsewhere(self, task: Task, run_id: str) -> None:
        self.out.elsewhere += 1
        self.out.runs[task.key] = {"run_id": run_id, "status": vocab.FINISHED, "skipped": True,
                                        "elsewhere": True}

    def _poll_deferred(self) -> None:
        """Points held by another driver: done when its run FINISHED; ours again when that
        run ended otherwise or its driver stopped showing signs of life."""
        parents: dict[str, bool] = {}  # the holders' sweeps, each looked up once a poll
        for key, (task, holder_id) in list(self.deferred.items()):
            run = self.tracker.run_status(holder_id)
            if run is not None and run.info.status == vocab.FINISHED:
                del self.deferred[key]
                self._elsewhere(task, holder_id)
            elif run is None or not self.tracker.lease_live(run, parents):
                del self.deferred[key]
                self.queue.appendleft(task)

    def _dispatch(self) -> None:
        while self.queue:
            slot = self.pool.idle_slot(self.cap)
            if slot is None:
                return
            task = self.queue.popleft()
            if task.run_id is None and not self._lease(task):
                continue  # another driver holds this point
            task.attempts += 1
            self.phase.start()  # at the first run
            ref = slot.handle.run.remote(task.spec_dict)
            self.inflight[ref] = (task, slot)
            slot.inflight += 1

    def _collect(self, ref: Any) -> None:
        task, slot = self.inflight.pop(ref)
        slot.inflight -= 1
        try:
            payload = ray.get(ref)
        except ray.exceptions.RayActorError as exc:
            self.out.worker_deaths += 1
            if slot in self.pool.slots:  # the first of its runs to report the death replaces it
                self.pool.replace(slot)
            self._retry(task, f"worker died: {_first_line(exc)}", "")
            return
        except ray.exceptions.RayTaskError as exc:
            cause = getattr(exc, "cause", None) or exc
            if isinstance(cause, KernelCompileError):  # every run of its kernel would fail
                raise SetupError(_first_line(cause)) from None
            self._retry(task, f"{type(cause).__name__}: {_first_line(cause)}", str(exc))
            return
        except ray.exceptions.RayError as exc:  # object lost, out of memory, ...: try again
            self._retry(task, f"{type(exc).__name__}: {_first_line(exc)}", str(exc))
            return
        if payload.get("key") != task.key:
            self._fail(task, f"the worker computed run key {payload.get('key')} for a spec "
                             f"whose key here is {task.key} (does the cluster run another "
                             "qlambda RESULTS_VERSION?)", "")
            return
        self.spool.add(task.key, task.run_id, task.spec_dict, payload, task.attempts)
        self._dispatch()  # keep the actor busy while we log
        self.tracker.finish_child(task.run_id, task.spec, payload, task.attempts)
        self.spool.logged(task.key)
        self.open.pop(task.key, None)
        self.out.finished += 1
        self.out.cpu_seconds += float(payload["result"].get("cpu_time_s", 0.0))
        self.out.runs[task.key] = {"run_id": task.run_id, "status": vocab.FINISHED}

    def _retry(self, task: Task, error: str, details: str) -> None:
        if task.attempts < self.max_attempts and self._signal is None:
            self.out.retries += 1
            self.queue.appendleft(task)  # next free actor, ahead of fresh runs
        elif self._signal is None:
            self._fail(task, error, details)

    def _fail(self, task: Task, error: str, details: str) -> None:
        self.tracker.fail_child(task.run_id, task.spec, error, details, task.attempts)
        self.open.pop(task.key, None)
        self.out.failed.append(f"{task.spec.label()} ({task.key}): {error}")
        self.out.runs[task.key] = {"run_id": task.run_id, "status": vocab.FAILED}

    def _stop(self) -> None:
        """Interrupted: record results that already arrived, stop the actors, and mark every
        child run still open KILLED; their points are redone by the next invocation."""
        if self.inflight:
            done, _ = ray.wait(list(self.inflight), num_returns=len(self.inflight), timeout=0)
            for ref in done:
                self._collect(ref)
        self.pool.shutdown()
        self.inflight.clear()
        self.deferred.clear()  # nothing of ours is open for them: the next invocation looks again
        for task in list(self.open.values()):
            self.tracker.kill_child(task.run_id, task.spec)
            self.out.killed += 1
            self.out.runs[task.key] = {"run_id": task.run_id, "status": vocab.KILLED}
        self.open.clear()

    def _abandon(self) -> None:
        """Something broke (e.g. the tracking store stayed away): try to mark open runs
        KILLED so the store does not claim they are running; results stay in the spool."""
        self.pool.shutdown()
        self.tracker.retry_timeout_s = min(self.tracker.retry_timeout_s, 5.0)
        for task in list(self.open.values()):
            try:
                self.tracker.kill_child(task.run_id, task.spec)
            except Exception:  # noqa: BLE001 - best effort on the way out
                break
        self.open.clear()


def machine_busy_s() -> float:
    """CPU seconds this machine's cores have been busy since boot, all programs (Linux's
    /proc/stat; NaN elsewhere): what a sweep's runs shared their cores with."""
    try:
        with open("/proc/stat") as stat:
            fields = stat.readline().split()
        user, nice, system, _idle, _iowait, irq, softirq, steal = map(int, fields[1:9])
        return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError):
        return float("nan")


def _process_table() -> dict[int, tuple[int, float]]:
    """pid -> (parent pid, CPU seconds so far) of every process (Linux's /proc; else {})."""
    table = {}
    tick = os.sysconf("SC_CLK_TCK")
    with contextlib.suppress(OSError):
        for name in os.listdir("/proc"):
            if not name.isdigit():
                continue
            try:
                with open(f"/proc/{name}/stat") as stat:
                    fields = stat.read().rsplit(")", 1)[1].split()
                table[int(name)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / tick)
            except (OSError, ValueError, IndexError):  # gone meanwhile
                continue
    return table


class RunPhase:
    """The run phase (the first run handed to an actor .. the last result recorded) and
    where the machine's CPU went in it: the driver, the local Ray's own processes, the
    actors (their runs, and around them), the rest (other programs)."""

    def __init__(self, processes: Callable[[], dict[int, float]] | None = None):
        self.processes = processes or dict
        self.started: tuple[float, float, float, dict[int, float]] | None = None

    def start(self) -> None:
        if self.started is None:
            self.started = (time.perf_counter(), time.process_time(), machine_busy_s(),
                            self.processes())

    def end(self, out: Outcome, actor_pids: set[int]) -> None:
        if self.started is None:
            return
        wall, cpu, machine, before = self.started
        out.run_phase_began = wall
        out.run_phase_s = time.perf_counter() - wall
        out.driver_cpu_s = time.process_time() - cpu
        out.machine_cpu_s = machine_busy_s() - machine
        used = {pid: v - before.get(pid, 0.0) for pid, v in self.processes().items()}
        out.actors_cpu_s = sum(v for pid, v in used.items() if pid in actor_pids)
        out.ray_cpu_s = sum(v for pid, v in used.items() if pid not in actor_pids)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
