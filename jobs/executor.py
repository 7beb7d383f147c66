"""Running a plan on Ray: the cluster connection, the actor pool, and the driver's loop.

The driver keeps every actor fed with at most ``inflight_per_worker`` runs (backpressure: a
queued run per actor hides the round trip, a long queue would hide nothing and make an
interrupted sweep lose more), and it is the only process that writes to MLflow: a result is
spooled, the actor gets its next run, and only then is the result logged, so logging overlaps
the actors' computing. A run that raises is retried, then recorded FAILED; a dead actor is
replaced and its runs redone; SIGINT/SIGTERM stops dispatching, records what already
finished, marks what was in flight KILLED and returns.

Before a point is started its child run is created and checked as a claim (``Tracker.holder``):
if another driver running an overlapping grid holds the point, our claim is withdrawn and the
point waits; it is counted as done elsewhere once that run FINISHED, and taken back if the
other driver dies or gives up. So two drivers on one grid leave one FINISHED run per point.
"""

from __future__ import annotations

import collections
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from jobs.errors import UserError
from jobs.grid import ClusterOptions, RunSpec
from jobs.spool import Spool
from jobs.tracking import FAILED, FINISHED, HEARTBEAT_S, KILLED, Tracker

WAIT_S = 0.25  # the loop's tick: how fast it notices a signal with nothing finishing
DEFERRED_POLL_S = 1.0  # how often points another driver holds are looked at again
RIVALS_POLL_S = 2.0  # how often a driver alone looks for another sweep on its experiment


# --- the cluster -------------------------------------------------------------------------
class RayCluster:
    """ray.init for the sweep, or the Ray already initialized by the caller (tests, notebooks)."""

    def __init__(self, opts: ClusterOptions):
        self.opts = opts
        self.owned = False
        self.start_seconds = 0.0

    def __enter__(self) -> RayCluster:
        import ray

        started = time.perf_counter()
        if not ray.is_initialized():
            self._connect(ray)
            self.owned = True
        self.start_seconds = time.perf_counter() - started
        return self

    def _connect(self, ray) -> None:
        import logging

        opts = self.opts
        common = dict(logging_level=logging.WARNING, log_to_driver=True)
        if opts.is_local:
            import os

            ray.init(address="local", num_cpus=opts.num_cpus or os.cpu_count() or 1,
                     include_dashboard=opts.dashboard, **common)
            return
        probe_address(opts.address, opts.connect_timeout_s)
        try:
            ray.init(address=opts.address, **common)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError) as exc:
            raise UserError(f"cluster.address={opts.address}: cannot join the Ray cluster "
                            f"({type(exc).__name__}: {_first_line(exc)})") from exc

    def workers(self) -> int:
        """Actors to start: cluster.num_workers, else one per CPU Ray knows of."""
        import ray

        if self.opts.num_workers:
            return self.opts.num_workers
        return max(1, int(ray.cluster_resources().get("CPU", 1)))

    def __exit__(self, *exc: Any) -> None:
        if self.owned:
            import ray

            ray.shutdown()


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
    try:
        import grpc
        from ray.core.generated import gcs_service_pb2, gcs_service_pb2_grpc
    except ImportError:  # Ray's private modules moved: ray.init will have to tell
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
    ready_ref: Any
    ready: bool = False
    inflight: int = 0


_SHARED: dict[str, Any] = {}  # the one pool kept warm between sweeps in a caller's Ray


class WorkerPool:
    def __init__(self, actor_cls: Any, size: int):
        self.actor_cls = actor_cls
        self.slots = [self._spawn() for _ in range(size)]
        self.replaced = 0
        self.alive = True
        self.shared_key: Any = None

    @classmethod
    def acquire(cls, key: Any, make_actor_cls, size: int, shared: bool = False) -> WorkerPool:
        """A pool of ``size`` actors. ``shared`` (Ray belongs to the caller: tests, notebooks):
        reuse the warm pool of the previous sweep if it has the same worker class and size,
        so a second sweep does not pay for compiling kernels again; kernels it lacks warm up
        on first use (outside the timed blocks). At most one pool is kept: its actors hold
        CPUs."""
        import ray

        # the driver's node id changes with every ray.init: a pool never outlives its Ray
        key = (key, size, ray.get_runtime_context().get_node_id())
        old = _SHARED.get("pool")
        if shared and old is not None and old.alive and old.shared_key == key:
            for slot in old.slots:
                slot.inflight = 0
            return old
        if old is not None:
            old.shutdown()
            _SHARED.clear()
        pool = cls(make_actor_cls(), size)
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
        return Slot(handle, handle.ready.remote())

    def replace(self, slot: Slot) -> Slot:
        import ray

        try:
            ray.kill(slot.handle, no_restart=True)
        except Exception:  # noqa: BLE001 - it is gone already
            pass
        new = self._spawn()
        self.slots[self.slots.index(slot)] = new
        self.replaced += 1
        return new

    def starting(self) -> dict[Any, Slot]:
        return {s.ready_ref: s for s in self.slots if not s.ready}

    def wait_first_ready(self, timeout_s: float) -> None:
        """Block until one actor has warmed up; a cluster without room fails here, before
        the parent run exists."""
        import ray

        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            pending = self.starting()
            if len(pending) < len(self.slots):
                return
            done, _ = ray.wait(list(pending), num_returns=1,
                               timeout=max(0.0, min(1.0, deadline - time.monotonic())))
            for ref in done:
                self.mark_ready(pending[ref])
        if len(self.starting()) == len(self.slots):
            raise UserError(f"no Ray worker started within cluster.start_timeout_s="
                            f"{timeout_s:g} s (does the cluster have a free CPU?)")

    def mark_ready(self, slot: Slot) -> bool:
        """True if the actor came up; False if it died starting (it is replaced)."""
        import ray

        try:
            ray.get(slot.ready_ref)  # raises if the actor died starting
        except ray.exceptions.RayError:
            if self.replaced > 3 * len(self.slots) + 3:
                raise
            self.replace(slot)
            return False
        slot.ready = True
        return True

    def idle_slot(self, cap: int) -> Slot | None:
        free = [s for s in self.slots if s.ready and s.inflight < cap]
        return min(free, key=lambda s: s.inflight) if free else None

    def shutdown(self) -> None:
        import ray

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


# --- one sweep's loop --------------------------------------------------------------------------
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
    signal: int | None = None


class Progress:
    """A tqdm bar on a terminal; elsewhere (CI, nightly logs) a line every 30 s."""

    def __init__(self, total: int, stream=None):
        self.stream = stream or sys.stderr
        self.total, self.started = total, time.monotonic()
        self.last_line = self.started
        self.bar = None
        if total and self.stream.isatty():
            from tqdm import tqdm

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
                 rerun: bool = False):
        self.pool, self.tracker, self.parent_id = pool, tracker, parent_id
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
        self.concurrent = False  # another sweep is (or was) at work: check every claim
        self._rivals_polled = float("-inf")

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
        import ray

        self.queue.extend(Task(s) for s in specs)
        previous = self._install_signals()
        try:
            if self._poll_rivals():
                # a newcomer: wait until every running driver has seen our parent run (they
                # poll every RIVALS_POLL_S), so any claim they made unchecked is older than
                # ours and our checks find it
                time.sleep(RIVALS_POLL_S + 1.0)
            while (self.queue or self.inflight or self.deferred) and self._signal is None:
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
                self._tick()
            if self._signal is not None:
                self._stop()
        except BaseException:
            self._abandon()
            raise
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)
            self.spool.close()
            if self.progress:
                self.progress.close()
        self.out.signal = self._signal
        return self.out

    def _tick(self) -> None:
        now = time.monotonic()
        if self.deferred and now - self._polled >= DEFERRED_POLL_S:
            self._polled = now
            self._poll_deferred()
        if now - self._beat >= HEARTBEAT_S:
            self._beat = now
            self.tracker.heartbeat(self.parent_id)
        if self.progress:
            self.progress.update(self.out.finished + len(self.out.failed) + self.out.elsewhere,
                                 len(self.inflight), len(self.out.failed))

    def _poll_rivals(self) -> bool:
        """Look for another sweep on the experiment (at most every RIVALS_POLL_S); once one
        is seen, every claim of this sweep is checked."""
        if not self.concurrent and time.monotonic() - self._rivals_polled >= RIVALS_POLL_S:
            self._rivals_polled = time.monotonic()
            self.concurrent = self.tracker.rivals(self.parent_id)
        return self.concurrent

    def _claim(self, task: Task) -> bool:
        """Create the point's child run; False if another driver holds the point (our claim
        is withdrawn, and the point waits in ``deferred`` or is done already)."""
        concurrent = self._poll_rivals()  # before creating: a claim unchecked is older
        run_id = self.tracker.start_child(task.spec, self.parent_id, self.child_tags)
        holder = (self.tracker.holder(task.spec, run_id, self.parent_id, self.since_ms)
                  if concurrent else None)
        if holder is None:
            task.run_id = run_id
            self.open[task.key] = task
            return True
        self.tracker.withdraw(run_id)
        if holder.info.status == FINISHED:
            self._elsewhere(task, holder.info.run_id)
        else:
            self.deferred[task.key] = (task, holder.info.run_id)
        return False

    def _elsewhere(self, task: Task, run_id: str) -> None:
        self.out.elsewhere += 1
        self.out.runs[task.key] = {"run_id": run_id, "status": FINISHED, "skipped": True,
                                        "elsewhere": True}

    def _poll_deferred(self) -> None:
        """Points held by another driver: done when its run FINISHED; ours again when that
        run ended otherwise or its driver stopped showing signs of life."""
        parents: dict[str, bool] = {}  # the holders' sweeps, each looked up once a poll
        for key, (task, holder_id) in list(self.deferred.items()):
            run = self.tracker.run_status(holder_id)
            if run is not None and run.info.status == FINISHED:
                del self.deferred[key]
                self._elsewhere(task, holder_id)
            elif run is None or not self.tracker.claim_live(run, parents):
                del self.deferred[key]
                self.queue.appendleft(task)

    def _dispatch(self) -> None:
        while self.queue:
            slot = self.pool.idle_slot(self.cap)
            if slot is None:
                return
            task = self.queue.popleft()
            if task.run_id is None and not self._claim(task):
                continue  # another driver holds this point
            task.attempts += 1
            ref = slot.handle.run.remote(task.spec_dict)
            self.inflight[ref] = (task, slot)
            slot.inflight += 1

    def _collect(self, ref: Any) -> None:
        import ray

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
        self.out.runs[task.key] = {"run_id": task.run_id, "status": FINISHED}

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
        self.out.runs[task.key] = {"run_id": task.run_id, "status": FAILED}

    def _stop(self) -> None:
        """Interrupted: record results that already arrived, stop the actors, and mark every
        child run still open KILLED; their points are redone by the next invocation."""
        import ray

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
            self.out.runs[task.key] = {"run_id": task.run_id, "status": KILLED}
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


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
