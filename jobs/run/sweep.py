"""The run wing's driver: a validated Sweep run on Ray actors, every run recorded in MLflow.

``python -m jobs.sweep`` (jobs/sweep.py) composes the config, calls ``run_sweep`` and, as the
sweep's last step, the report. The order of events is the contract:

1. (jobs/sweep.py, jobs.run.config) compose the config and validate it into RunSpecs -- bad
   input stops here;
2. probe the tracking store without writing; replay results a dead driver left in the spool;
   ask which run keys are FINISHED already, and plan: runs to start, runs to skip;
3. (``--dry-run`` prints the plan and stops; with nothing to start no Ray is started)
4. on a local Ray, compile the kernels of the sweep's learners here, once, before any actor
   starts (they load them from the kernel cache; a kernel that does not compile stops here,
   exit 3); join or start Ray (a cluster that does not answer stops here; a local Ray that
   fails to start or dies is started once more; a local one starts while a thread creates
   store and experiment, a cluster is joined before they are created), start the actors,
   and only once one is warm create the parent run;
5. run, record, then ``then(Recorded)`` (the entry module's report, while Ray shuts down
   in the background), exit 0 / 1 (runs failed) / 130, 143.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import qlambda
from jobs import provenance, vocab
from jobs.errors import RunsFailed, SetupError, SweepAborted, one_line
from jobs.run import spool as spool_mod
from jobs.run.config import config_yaml
from jobs.run.executor import Executor, Outcome, Progress, RayCluster, WorkerPool, Workers
from jobs.run.grid import Plan, RunSpec, Sweep, plan
from jobs.run.spool import Spool, driver_id
from jobs.run.tracking import Tracker, TrackingError
from jobs.run.worker import WorkerCore, actor_class, learners_of


@dataclass(frozen=True)
class Recorded:
    """A sweep whose runs are all recorded and whose parent run has ended: what a step
    after the run (the report) needs to find it."""

    sweep: Sweep
    tracking_uri: str
    experiment: str
    parent_run_id: str
    store_dir: Path
    out: TextIO


# --- the sweep ---------------------------------------------------------------------------------
def run_sweep(sweep: Sweep, *, worker_cls: type | None = None, cwd: str | None = None,
              out=None, result: dict[str, Any] | None = None,
              then: Callable[[Recorded], None] | None = None) -> int:
    """Run a validated sweep; returns the exit code (raises RunsFailed if runs failed).

    ``then``, if given, is called once the runs are recorded and the parent run has ended,
    before the summary line (jobs/sweep.py passes the report). ``result``, if given,
    receives "parent_run_id" (as soon as the parent run exists), "tracking_uri",
    "experiment" and, at the end, "outcome" (the executor's Outcome)."""
    result = {} if result is None else result
    out = out or sys.stdout
    started = time.perf_counter()
    tracker = Tracker(sweep.tracking, cwd)
    tracker.probe()
    if not sweep.dry_run and tracker.store_exists():
        _recover(tracker, out)
    the_plan = plan(sweep.specs, tracker.finished_runs(), sweep.rerun)
    if sweep.dry_run:
        print_plan(sweep, the_plan, tracker.uri, out)
        return 0
    learners, compile_s = learners_of(the_plan.todo), 0.0
    if the_plan.todo and sweep.cluster.is_local:
        # once, here, before the actors start: they load what this wrote to the kernel cache
        # (actors on a cluster warm up themselves, one compiling per node)
        compile_s = compile_kernels(learners)
    cluster = RayCluster(sweep.cluster) if the_plan.todo else None
    try:
        code = _run_and_report(sweep, the_plan, tracker, cluster, worker_cls, learners,
                               compile_s, started, result, then, out)
    finally:
        if cluster is not None:
            cluster.wait_stopped()
    return code


def _run_and_report(sweep, the_plan, tracker, cluster, worker_cls, learners, compile_s,
                    started, result, then, out) -> int:
    # A local Ray's start is mostly waiting for its processes: a fresh store is made
    # meanwhile, in a thread (a copy of the template; MLflow's migrations, about 3 CPU-s,
    # where there is none yet). A cluster is joined first: one that does not answer leaves
    # no store behind.
    with ThreadPoolExecutor(1, thread_name_prefix="store") as side:
        overlap = cluster is not None and sweep.cluster.is_local
        store_ready = side.submit(tracker.ensure_experiment) if overlap else None
        with cluster or contextlib.nullcontext():
            store_ready = store_ready or side.submit(tracker.ensure_experiment)
            pool, workers = _start_workers(sweep, cluster, worker_cls, learners, store_ready)
            outcome, parent_id = _record_runs(sweep, the_plan, tracker, cluster, workers,
                                              pool, compile_s, started, result)
    result["outcome"] = outcome
    if then is not None:  # Ray shuts down meanwhile (RayCluster.__exit__)
        then(Recorded(sweep, tracker.uri, tracker.experiment_name, parent_id,
                      tracker.store_dir, out))
    _summary(sweep, the_plan, outcome, tracker, parent_id, started, out)
    if outcome.signal:
        return 128 + outcome.signal
    if outcome.failed:
        raise RunsFailed(outcome.failed)
    return 0


def _start_workers(sweep, cluster, worker_cls, learners, store_ready):
    """The actors started and one of them warm (the pool and its Workers; None, None with
    nothing to run), once ``store_ready`` (the store and experiment) is done."""
    workers = Workers(cluster, lambda: _start_pool(sweep, cluster, worker_cls, learners),
                      sweep.cluster.start_timeout_s) if cluster else None
    try:
        store_ready.result()
        # the wait for a warm actor that is left
        return (workers.wait_first_ready() if workers else None), workers
    except BaseException:
        if workers is not None:
            workers.pool.shutdown()  # not kept warm: its actors could not start or warm up
        raise


def _record_runs(sweep, the_plan, tracker, cluster, workers, pool, compile_s, started,
                 result):
    """The parent run, the runs run and recorded under it, the parent ended: (Outcome, its
    run id)."""
    prov = provenance.provenance()
    parent_id = tracker.start_parent(
        name=f"{sweep.preset} {sweep.sweep_id[:8]}", tags=parent_tags(sweep, prov),
        params=parent_params(sweep, the_plan, tracker, pool),
        artifacts={vocab.A_CONFIG: config_yaml(sweep.config), vocab.A_PROVENANCE: prov})
    result.update(parent_run_id=parent_id, tracking_uri=tracker.uri,
                  experiment=tracker.experiment_name)
    try:
        outcome = _execute(sweep, the_plan, tracker, parent_id, workers, prov)
    except BaseException as exc:
        _end_failed_parent(tracker, parent_id, exc)
        raise
    finally:
        if workers is not None:
            workers.pool.release()
    runs = {spec.key: {"run_id": run_id, "status": "FINISHED", "skipped": True}
            for spec, run_id in the_plan.skip} | outcome.runs
    status = ("KILLED" if outcome.signal else "FAILED" if outcome.failed else "FINISHED")
    tracker.close_orphans(parent_id)
    tracker.log_artifact(parent_id, vocab.A_RUNS, _runs_listing(sweep, runs))
    tracker.end_parent(parent_id, status, parent_metrics(
        the_plan, outcome, started, cluster, tracker, workers and workers.pool, compile_s))
    return outcome, parent_id


def compile_kernels(learners, stream=None) -> float:
    """Compile (or load) the kernels of ``learners`` in this process, saying so on stderr
    when it compiles or waits for another process's compile ("compiling kernels (once per
    code version): q, pw, fast ... 13 s"; nothing when they load from the cache). A kernel
    numba cannot compile is a SetupError: one line naming numba and the kernel, exit 3."""
    stream = stream or sys.stderr
    said: list[str] = []

    def progress(message: str) -> None:
        if said:  # waiting for another process, then compiling: a line each
            print(file=stream)
        print(f"{message} ...", end="", file=stream, flush=True)
        said.append(message)

    try:
        # load=False: the driver runs no kernel, and loading cached ones costs it 0.6 CPU-s
        seconds = qlambda.warm_up(learners, step_api=False, progress=progress, load=False)
    except qlambda.KernelCompileError as exc:
        if said:
            print(file=stream, flush=True)
        raise SetupError(one_line(exc)) from exc
    if said:
        print(f" {seconds:.0f} s", file=stream, flush=True)
    return seconds


def _start_pool(sweep: Sweep, cluster, worker_cls: type | None, learners):
    """The actors, started (not yet warm: see WorkerPool.wait_first_ready)."""
    options = dict(spread=not sweep.cluster.is_local)
    worker = worker_cls or WorkerCore
    return WorkerPool.acquire((worker, tuple(options.items())),
                              lambda: actor_class(worker, **options), cluster.workers(),
                              shared=not cluster.owned, learners=learners)


def _execute(sweep, the_plan, tracker, parent_id, workers, prov):
    """Run the plan's runs on the pool (nothing to run: an empty outcome)."""
    if not the_plan.todo:
        return Outcome()
    child_tags = {vocab.TAG_PRESET: sweep.preset, vocab.TAG_SWEEP_ID: sweep.sweep_id,
                  vocab.TAG_CODE_VERSION: prov["code_version"],
                  vocab.TAG_RESULTS_VERSION: str(qlambda.RESULTS_VERSION),
                  vocab.TAG_GIT_COMMIT: prov["git_commit"],
                  vocab.TAG_PACKAGES: provenance.packages_line()}
    spool = Spool(tracker.store_dir / "spool", parent_id,
                  {"tracking_uri": tracker.uri, "experiment": tracker.experiment_name,
                   "parent_run_id": parent_id, "driver": driver_id(), "child_tags": child_tags})
    executor = Executor(pool=workers.pool, tracker=tracker, parent_id=parent_id,
                        child_tags=child_tags, spool=spool, max_retries=sweep.max_retries,
                        inflight_per_worker=sweep.cluster.inflight_per_worker,
                        progress=Progress(len(the_plan.todo)), rerun=sweep.rerun,
                        check=workers.cluster.check, restart=workers.restart,
                        processes=workers.cluster.processes)
    try:
        return executor.run(list(the_plan.todo))
    except Exception as exc:
        if isinstance(exc, TrackingError):
            kept = f"; unrecorded results are kept in {spool.path} and the next sweep " \
                   "records them" if spool.path.exists() else ""
            raise SweepAborted(f"{exc}{kept}") from exc
        raise


def _end_failed_parent(tracker, parent_id: str, exc: BaseException) -> None:
    """A sweep that broke still leaves a complete record: parent FAILED, with the reason."""

    tracker.retry_timeout_s = min(tracker.retry_timeout_s, 5.0)
    status = "KILLED" if isinstance(exc, KeyboardInterrupt) else "FAILED"
    try:
        tracker.end_parent(parent_id, status, {}, {vocab.TAG_ERROR: one_line(
            f"{type(exc).__name__}: {exc}")})
    except Exception:  # noqa: BLE001 - the store may be what broke
        pass


def _recover(tracker, out) -> None:
    """Before planning: record results a dead driver left in the spool, and mark sweeps it
    left RUNNING as KILLED (their unfinished points are simply redone)."""
    finished = None
    for pending in spool_mod.pending(tracker.store_dir / "spool", tracker.uri,
                                     tracker.experiment_name):
        if spool_mod.driver_alive(pending.header):
            continue
        pending = spool_mod.take(pending)  # two sweeps starting at once: one replays it
        if pending is None:
            continue
        if finished is None:  # the first spool to replay: its results need the experiment
            tracker.ensure_experiment()
            finished = tracker.finished_runs()
        replayed = 0
        for entry in pending.entries:
            if entry["key"] in finished:
                continue
            spec = RunSpec.from_dict(entry["spec"])
            run_id = entry.get("run_id") or tracker.start_child(
                spec, pending.header.get("parent_run_id", ""), pending.header.get("child_tags", {}))
            tracker.finish_child(run_id, spec, entry["payload"], entry.get("attempts", 1))
            finished[entry["key"]] = run_id
            replayed += 1
        spool_mod.discard(pending)
        if replayed:
            print(f"recorded {replayed} result(s) left unrecorded in {pending.path.name} "
                  "by an earlier sweep", file=out)
    tracker.mark_stale()


# --- what is recorded on the parent run --------------------------------------------------
def parent_tags(sweep: Sweep, prov: dict[str, Any]) -> dict[str, str]:
    return {vocab.TAG_PRESET: sweep.preset, vocab.TAG_SWEEP_ID: sweep.sweep_id,
            vocab.TAG_CODE_VERSION: prov["code_version"],
            vocab.TAG_RESULTS_VERSION: str(qlambda.RESULTS_VERSION),
            vocab.TAG_GIT_COMMIT: prov["git_commit"], vocab.TAG_HOST: prov["host"]["host"]}


def parent_params(sweep: Sweep, the_plan: Plan, tracker, pool) -> dict[str, Any]:
    specs = sweep.specs
    params = {
        "preset": sweep.preset, vocab.P_RUNS: len(specs), "runs_to_start": len(the_plan.todo),
        "runs_skipped": len(the_plan.skip), "rerun": sweep.rerun,
        "mazes": len({(s.maze_seed, s.maze_index, s.maze_size) for s in specs}),
        "systems": len({(s.algorithm, s.lam, s.beta) for s in specs}),
        "seeds": len({s.seed for s in specs}), "steps": specs[0].steps if specs else 0,
        "tracking_uri": tracker.uri, "cluster_address": sweep.cluster.address,
        "workers": len(pool.slots) if pool else 0, "max_retries": sweep.max_retries,
        "curve_every": sweep.tracking.curve_every,
    }
    params |= {f"pkg.{k}": v for k, v in provenance.package_versions().items()}
    return params


def parent_metrics(the_plan: Plan, outcome, started: float, cluster, tracker,
                   pool, compile_s: float = 0.0) -> dict[str, float]:
    return {"workers_ready_s": getattr(pool, "ready_seconds", 0.0),
            "workers_warm_s": getattr(pool, "warm_seconds", 0.0),
            "kernels_compile_s": compile_s,
            "run_phase_s": outcome.run_phase_s, "driver_cpu_s": outcome.driver_cpu_s,
            "run_phase_start_s": (outcome.run_phase_began - started
                                  if outcome.run_phase_s else 0.0),
            "machine_cpu_s": outcome.machine_cpu_s, "actors_cpu_s": outcome.actors_cpu_s,
            "ray_cpu_s": outcome.ray_cpu_s,
            "ray_restarts": cluster.restarts if cluster else 0,
            "runs_finished": outcome.finished, "runs_failed": len(outcome.failed),
            "runs_killed": outcome.killed, "runs_skipped": len(the_plan.skip),
            "runs_elsewhere": outcome.elsewhere,
            "retries": outcome.retries, "worker_deaths": outcome.worker_deaths,
            "runs_cpu_s": outcome.cpu_seconds,
            "ray_start_s": cluster.start_seconds if cluster else 0.0,
            "tracking_write_s": tracker.write_seconds,
            "wall_time_s": time.perf_counter() - started}


def _runs_listing(sweep: Sweep, runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """runs.json on the parent: every grid point of this sweep and the run that holds it
    (a skipped point points at the older run), so a report needs no guessing."""
    return {"sweep_id": sweep.sweep_id, "preset": sweep.preset, "runs": [
        {"key": s.key, "system": s.system, "algorithm": s.algorithm, "lam": s.lam,
         "beta": s.beta, "maze_index": s.maze_index, "seed": s.seed, **runs.get(s.key, {})}
        for s in sweep.specs]}


# --- output --------------------------------------------------------------------------------------
def print_plan(sweep: Sweep, the_plan: Plan, uri: str, out) -> None:
    for spec in the_plan.todo:
        print(f"start  {spec.key}  {spec.label()}", file=out)
    for spec, run_id in the_plan.skip:
        print(f"skip   {spec.key}  {spec.label()}  (FINISHED run {run_id})", file=out)
    print(f"dry run: {len(sweep.specs)} runs in the grid: {len(the_plan.todo)} to start, "
          f"{len(the_plan.skip)} to skip (FINISHED in {uri}); nothing was started", file=out)


def _summary(sweep, the_plan, outcome, tracker, parent_id, started, out) -> None:
    wall = time.perf_counter() - started
    parts = [f"{outcome.finished} finished", f"{len(the_plan.skip)} skipped"]
    if outcome.failed:
        parts.append(f"{len(outcome.failed)} failed")
    if outcome.killed:
        parts.append(f"{outcome.killed} killed")
    if outcome.elsewhere:
        parts.append(f"{outcome.elsewhere} run by another sweep")
    print(f"sweep {sweep.sweep_id} ({sweep.preset}): {len(sweep.specs)} runs: "
          f"{', '.join(parts)} in {wall:.1f} s; parent run {parent_id} in {tracker.uri}", file=out)
    if outcome.signal:
        print("interrupted: run the same command again to resume", file=out)
    if tracker.is_local_sqlite:
        print(f"browse: mlflow ui --backend-store-uri {tracker.uri}, then "
              f"{vocab.ui_runs_url('http://127.0.0.1:5000', tracker.experiment_id)}", file=out)
    elif tracker.uri.startswith(("http://", "https://")):
        print(f"browse: {vocab.ui_runs_url(tracker.uri, tracker.experiment_id)}", file=out)


