"""``python -m jobs.sweep [options] [overrides...]``: Hydra grids on Ray actors, runs in MLflow.

With no arguments it reproduces Table 1 of the paper on this machine (a private local Ray,
MLflow in ``qlambda-runs/``). The order of events is the contract:

1. compose the config (Hydra's compose API: we parse the command line, so every mistake
   is one line) and validate it into RunSpecs -- bad input stops here;
2. probe the tracking store without writing; replay results a dead driver left in the spool;
   ask which run keys are FINISHED already, and plan: runs to start, runs to skip;
3. (``--dry-run`` prints the plan and stops; with nothing to start no Ray is started)
4. on a local Ray, compile the kernels of the sweep's learners here, once, before any actor
   starts (they load them from the kernel cache; a kernel that does not compile stops here,
   exit 3); join or start Ray (a cluster that does not answer stops here; a local Ray that
   fails to start or dies is started once more), start the actors, create store and
   experiment while they warm up, and only once one is warm create the parent run;
5. run, record, report (``jobs.table1`` if present), exit 0 / 1 (runs failed) / 130, 143.
"""

from __future__ import annotations

import contextlib
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from jobs.errors import SetupError, SweepAborted, UserError, cli_errors, one_line

if TYPE_CHECKING:  # the core is imported when a sweep is validated, not for --help
    from jobs.run.grid import Plan, Sweep

PROG = "python -m jobs.sweep"
CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
CONFIG_NAME = "sweep"
HYDRA_VERSION_BASE = "1.3"

USAGE = f"""\
usage: {PROG} [--cfg job|hydra|all] [--dry-run] [--debug] [--config-dir DIR] [override ...]

Runs a grid of qlambda runs on Ray and records every run in MLflow. Overrides use Hydra's
syntax; the default reproduces Table 1 of the paper (experiment=table1).

  experiment=smoke | table1 | lambda_beta     a preset (conf/experiment/)
  seeds=[0,1,2] maze.size=50 maze.count=5      any grid value
  systems.lambdas=[0.9,0.95] systems.betas=[0.2,0.3]
  run.steps=100000                             run length
  tracking.uri=http://host:5000                an MLflow tracking server (default: ./qlambda-runs)
  cluster.address=auto | host:6379 | ray://host:10001   join a Ray cluster (default: local)
  rerun=true                                   rerun points that already have a FINISHED run

options:
  --cfg job|hydra|all   print the resolved config and the run count, start nothing
  --dry-run             print the runs it would start and skip, start nothing (= dry_run=true)
  --debug               tracebacks instead of one-line errors (= debug=true, QLAMBDA_DEBUG=1)
  --config-dir DIR      also search DIR for configs (e.g. DIR/experiment/mine.yaml)
  -h, --help            this text
"""


# --- the command line -----------------------------------------------------------------------
@dataclass
class Args:
    overrides: list[str] = field(default_factory=list)
    cfg: str | None = None
    dry_run: bool = False
    debug: bool = False
    config_dir: str | None = None
    help: bool = False


def parse_args(argv: list[str]) -> Args:
    args, it = Args(), iter(argv)
    for arg in it:
        if arg in ("-h", "--help"):
            args.help = True
        elif arg in ("--cfg", "-c") or arg.startswith("--cfg="):
            args.cfg = arg.split("=", 1)[1] if "=" in arg else next(it, None)
            if args.cfg not in ("job", "hydra", "all"):
                raise UserError(f"--cfg takes job, hydra or all, got {args.cfg!r}")
        elif arg == "--dry-run":
            args.dry_run = True
        elif arg == "--debug":
            args.debug = True
        elif arg in ("--config-dir", "-cd") or arg.startswith("--config-dir="):
            args.config_dir = arg.split("=", 1)[1] if "=" in arg else next(it, None)
            if not args.config_dir:
                raise UserError("--config-dir needs a directory")
        elif arg.startswith("-"):
            raise UserError(f"unknown option {arg!r} (see {PROG} --help)")
        else:
            args.overrides.append(arg)
    return args


# --- composing the config ---------------------------------------------------------------------
def compose_config(overrides: list[str], config_dir: str | None = None,
                   with_hydra: bool = False):
    """Hydra's compose over conf/ (+ config_dir); every Hydra/YAML error becomes a UserError."""
    from hydra import compose, initialize_config_dir

    overrides = list(overrides)
    if config_dir is not None:
        path = Path(config_dir).expanduser().resolve()
        if not path.is_dir():
            raise UserError(f"--config-dir {config_dir}: not a directory")
        overrides.append(f"hydra.searchpath=[file://{path}]")
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base=HYDRA_VERSION_BASE,
                                   job_name="sweep"):
            return compose(CONFIG_NAME, overrides=overrides, return_hydra_config=with_hydra)
    except Exception as exc:  # noqa: BLE001 - Hydra, OmegaConf and YAML raise many types
        raise UserError(_composition_message(exc, overrides)) from exc


def _composition_message(exc: BaseException, overrides: list[str]) -> str:
    from hydra.errors import MissingConfigException

    text = str(exc)
    if isinstance(exc, MissingConfigException):
        head = text.splitlines()[0]
        listed = text.split("Available options", 1)[-1] if "Available options" in text else ""
        options = [ln.strip() for ln in listed.splitlines()[1:]
                   if ln.startswith("\t") and "provider=" not in ln]
        missing = head.split("Could not find", 1)[-1].strip(" '")
        group, _, name = missing.rpartition("/")
        if group and options:
            return f"{group}={name}: no such {group} config (available: {', '.join(options)})"
        return one_line(head)
    cause = exc.__cause__
    if cause is not None and "not in struct" in str(cause):
        key = getattr(cause, "full_key", None) or text.split("'")[1]
        return f"unknown config key {key!r}" + _known_siblings(str(key))
    from hydra.errors import OverrideParseException

    if isinstance(exc, OverrideParseException):
        bad = _unparsable(overrides)
        if bad is not None:
            return f"cannot parse override {bad!r}: {text.splitlines()[0]}"
    if type(exc).__module__.startswith("yaml"):
        return f"malformed YAML in a config file: {one_line(text)}"
    return one_line(text if cause is None else f"{text} ({cause})")


def _unparsable(overrides: list[str]) -> str | None:
    """The first override Hydra's grammar rejects (its message does not say which)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    for override in overrides:
        try:
            parser.parse_override(override)
        except Exception:  # noqa: BLE001 - any parse error marks the culprit
            return override
    return None


def _known_siblings(key: str) -> str:
    """' (maze has: blocked, count, ...)': the keys the user probably meant."""
    try:
        from omegaconf import OmegaConf

        cfg = compose_config([])
        parent = key.rpartition(".")[0]
        node = OmegaConf.select(cfg, parent) if parent else cfg
        return f" ({parent or 'the config'} has: {', '.join(sorted(node.keys()))})"
    except Exception:  # noqa: BLE001 - a hint, never a second error
        return ""


def resolve(cfg) -> dict[str, Any]:
    from omegaconf import OmegaConf

    try:
        return OmegaConf.to_container(cfg, resolve=True)
    except Exception as exc:  # noqa: BLE001 - interpolation errors of many kinds
        raise UserError(f"cannot resolve the config: {one_line(exc)}") from exc


def load_sweep(overrides: list[str], config_dir: str | None = None) -> Sweep:
    """Compose + validate: the Sweep for these overrides (what tests and notebooks call)."""
    from jobs.run.grid import parse_sweep

    return parse_sweep(resolve(compose_config(overrides, config_dir)))


def config_yaml(config: dict[str, Any]) -> str:
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml(OmegaConf.create(config))


# --- the sweep ---------------------------------------------------------------------------------
def run_sweep(sweep: Sweep, *, worker_cls: type | None = None, cwd: str | None = None,
              out=None, result: dict[str, Any] | None = None) -> int:
    """Run a validated sweep; returns the exit code (raises RunsFailed if runs failed).

    ``result``, if given, receives "parent_run_id" (as soon as the parent run exists),
    "tracking_uri", "experiment" and, at the end, "outcome" (the executor's Outcome)."""
    result = {} if result is None else result
    from jobs import provenance, schema
    from jobs.run.grid import plan
    from jobs.run.tracking import Tracker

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
    # here, not at the top: --help and bad input answer without importing Ray (0.5 s)
    from jobs.run.executor import RayCluster, Workers
    from jobs.run.worker import learners_of

    learners, compile_s = learners_of(the_plan.todo), 0.0
    if the_plan.todo and sweep.cluster.is_local:
        # once, here, before the actors start: they load what this wrote to the kernel cache
        # (actors on a cluster warm up themselves, one compiling per node)
        compile_s = compile_kernels(learners)
    cluster = RayCluster(sweep.cluster) if the_plan.todo else None
    with cluster or contextlib.nullcontext():
        workers = Workers(cluster, lambda: _start_pool(sweep, cluster, worker_cls, learners),
                          sweep.cluster.start_timeout_s) if cluster else None
        # the actors start (a process each, then their kernels) in their own processes
        # meanwhile: opening a fresh store (importing MLflow, creating its tables) takes as long
        tracker.ensure_experiment()
        try:  # the wait for a warm actor that is left (no longer overlapped)
            pool = workers.wait_first_ready() if workers else None
        except BaseException:
            workers.pool.shutdown()  # not kept warm: its actors could not start or warm up
            raise
        prov = provenance.provenance()
        parent_id = tracker.start_parent(
            name=f"{sweep.preset} {sweep.sweep_id[:8]}", tags=parent_tags(sweep, prov),
            params=parent_params(sweep, the_plan, tracker, pool),
            artifacts={"config.yaml": config_yaml(sweep.config), "provenance.json": prov})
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
        tracker.log_artifact(parent_id, schema.A_RUNS, _runs_listing(sweep, runs))
        tracker.end_parent(parent_id, status, parent_metrics(
            the_plan, outcome, started, cluster, tracker, workers and workers.pool, compile_s))
    result["outcome"] = outcome
    _report(sweep, tracker, parent_id, out)
    _summary(sweep, the_plan, outcome, tracker, parent_id, started, out)
    if outcome.signal:
        return 128 + outcome.signal
    if outcome.failed:
        from jobs.errors import RunsFailed

        raise RunsFailed(outcome.failed)
    return 0


def compile_kernels(learners, stream=None) -> float:
    """Compile (or load) the kernels of ``learners`` in this process, saying so on stderr
    when it compiles or waits for another process's compile ("compiling kernels (once per
    code version): q, pw, fast ... 13 s"; nothing when they load from the cache). A kernel
    numba cannot compile is a SetupError: one line naming numba and the kernel, exit 3."""
    import qlambda  # the core (numba: 0.7 s) is imported when a sweep runs, not for --help

    stream = stream or sys.stderr
    said: list[str] = []

    def progress(message: str) -> None:
        if said:  # waiting for another process, then compiling: a line each
            print(file=stream)
        print(f"{message} ...", end="", file=stream, flush=True)
        said.append(message)

    try:
        seconds = qlambda.warm_up(learners, step_api=False, progress=progress)
    except qlambda.KernelCompileError as exc:
        if said:
            print(file=stream, flush=True)
        raise SetupError(one_line(exc)) from exc
    if said:
        print(f" {seconds:.0f} s", file=stream, flush=True)
    return seconds


def _start_pool(sweep: Sweep, cluster, worker_cls: type | None, learners):
    """The actors, started (not yet warm: see WorkerPool.wait_first_ready)."""
    from jobs.run.executor import WorkerPool
    from jobs.run.worker import WorkerCore, actor_class

    options = dict(ship_code=sweep.cluster.ship_code, spread=not sweep.cluster.is_local)
    worker = worker_cls or WorkerCore
    return WorkerPool.acquire((worker, tuple(options.items())),
                              lambda: actor_class(worker, **options), cluster.workers(),
                              shared=not cluster.owned, learners=learners)


def _execute(sweep, the_plan, tracker, parent_id, workers, prov):
    """Run the plan's runs on the pool (nothing to run: an empty outcome)."""
    from jobs.run.executor import Executor, Outcome, Progress
    from jobs.run.spool import Spool, driver_id
    from jobs.run.tracking import TAG_PACKAGES
    from jobs.schema import (
        TAG_CODE_VERSION,
        TAG_GIT_COMMIT,
        TAG_PRESET,
        TAG_RESULTS_VERSION,
        TAG_SWEEP_ID,
    )

    if not the_plan.todo:
        return Outcome()
    import qlambda
    from jobs import provenance
    child_tags = {TAG_PRESET: sweep.preset, TAG_SWEEP_ID: sweep.sweep_id,
                  TAG_CODE_VERSION: prov["code_version"],
                  TAG_RESULTS_VERSION: str(qlambda.RESULTS_VERSION),
                  TAG_GIT_COMMIT: prov["git_commit"], TAG_PACKAGES: provenance.packages_line()}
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
        from jobs.run.tracking import TrackingError

        if isinstance(exc, TrackingError):
            kept = f"; unrecorded results are kept in {spool.path} and the next sweep " \
                   "records them" if spool.path.exists() else ""
            raise SweepAborted(f"{exc}{kept}") from exc
        raise


def _end_failed_parent(tracker, parent_id: str, exc: BaseException) -> None:
    """A sweep that broke still leaves a complete record: parent FAILED, with the reason."""
    from jobs.run.tracking import TAG_ERROR

    tracker.retry_timeout_s = min(tracker.retry_timeout_s, 5.0)
    status = "KILLED" if isinstance(exc, KeyboardInterrupt) else "FAILED"
    try:
        tracker.end_parent(parent_id, status, {}, {TAG_ERROR: one_line(
            f"{type(exc).__name__}: {exc}")})
    except Exception:  # noqa: BLE001 - the store may be what broke
        pass


def _recover(tracker, out) -> None:
    """Before planning: record results a dead driver left in the spool, and mark sweeps it
    left RUNNING as KILLED (their unfinished points are simply redone)."""
    from jobs.run import spool as spool_mod
    from jobs.run.grid import RunSpec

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
    import qlambda
    from jobs import schema

    return {schema.TAG_PRESET: sweep.preset, schema.TAG_SWEEP_ID: sweep.sweep_id,
            schema.TAG_CODE_VERSION: prov["code_version"],
            schema.TAG_RESULTS_VERSION: str(qlambda.RESULTS_VERSION),
            schema.TAG_GIT_COMMIT: prov["git_commit"], "qlambda.host": prov["host"]["host"]}


def parent_params(sweep: Sweep, the_plan: Plan, tracker, pool) -> dict[str, Any]:
    from jobs import provenance, schema

    specs = sweep.specs
    params = {
        "preset": sweep.preset, schema.P_RUNS: len(specs), "runs_to_start": len(the_plan.todo),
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


def _report(sweep: Sweep, tracker, parent_id: str, out) -> None:
    if not sweep.report:
        return
    try:
        from jobs.report import table1
    except ModuleNotFoundError as exc:
        if exc.name in ("jobs.report", "jobs.report.table1"):
            return  # the aggregator is optional: a sweep without it is complete
        raise
    try:  # the report's files go under the store dir: the cwd stays clean
        table1.report_for_sweep(tracker.uri, tracker.experiment_name, parent_id,
                                out_dir=tracker.store_dir / "reports" / parent_id, echo=out)
    except Exception as exc:  # noqa: BLE001 - the runs are recorded; the report is extra
        print(f"{PROG}: warning: the Table 1 report failed: {one_line(exc)}", file=sys.stderr)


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
        print(f"browse: mlflow ui --backend-store-uri {tracker.uri}", file=out)


# --- main ----------------------------------------------------------------------------------
def _main(argv: list[str]) -> int:
    args = parse_args(argv)
    if args.help:
        print(USAGE, end="")
        return 0
    cfg = compose_config(args.overrides, args.config_dir, with_hydra=args.cfg in ("hydra", "all"))
    if args.cfg:
        return _print_cfg(cfg, args.cfg)
    config = resolve(cfg)
    if args.dry_run:
        config["dry_run"] = True
    if args.debug:
        config["debug"] = True
    from jobs.run.grid import parse_sweep

    return run_sweep(parse_sweep(config))


def _print_cfg(cfg, which: str) -> int:
    from omegaconf import OmegaConf, open_dict

    # Hydra's own node holds runtime-only values (???): shown as written, like Hydra does
    hydra_yaml = OmegaConf.to_yaml(OmegaConf.create({"hydra": cfg.hydra})) if "hydra" in cfg else ""
    if which == "hydra":
        print(hydra_yaml, end="")
        return 0
    job = OmegaConf.create(cfg)
    with open_dict(job):
        job.pop("hydra", None)
    config = resolve(job)
    print(OmegaConf.to_yaml(OmegaConf.create(config)), end="")
    if which == "all":
        print(hydra_yaml, end="")
    from jobs.run.grid import parse_sweep

    sweep = parse_sweep(config)
    print(f"# {len(sweep.specs)} runs: {_grid_shape(sweep)}; sweep id {sweep.sweep_id}")
    return 0


def _grid_shape(sweep: Sweep) -> str:
    specs = sweep.specs
    mazes = len({(s.maze_seed, s.maze_index) for s in specs})
    systems = {(s.algorithm, s.lam, s.beta) for s in specs}
    names = sorted({s.system for s in specs}, key=lambda n: (n != "Q-learning", n))
    seeds = len({s.seed for s in specs})
    listed = f" ({', '.join(names)})" if len(names) == len(systems) else ""
    return f"{mazes} maze(s) x {len(systems)} system(s){listed} x {seeds} seed(s)"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    return cli_errors(_main, argv, PROG)


if __name__ == "__main__":
    sys.exit(main())

