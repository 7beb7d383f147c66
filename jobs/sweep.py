"""``python -m jobs.sweep [options] [overrides...]``: Hydra grids on Ray actors, runs in MLflow,
then the report.

With no arguments it reproduces Table 1 of the paper on this machine (a private local Ray,
MLflow in ``qlambda-runs/``). This module is the command: it parses the command line,
composes the config (jobs.run.config), runs the sweep (jobs.run.sweep.run_sweep) and, as its
last step, builds the report (``report_step``), then exits with the
sweep's code (jobs.errors.cli_errors: one line and the exit code for every error).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

from jobs.report.standby import Standby, StandbyLost

# The command starts its report's standby before anything else: the imports below take 0.6 s
# on one core while the other idles, and the standby's own imports use it (see _main)
EARLY_STANDBY = Standby.start() if __name__ == "__main__" else None

from jobs.cli import cli_errors, exit_fast  # noqa: E402
from jobs.errors import UserError, one_line  # noqa: E402
from jobs.run.config import compose_config, print_cfg, resolve  # noqa: E402
from jobs.run.grid import parse_sweep  # noqa: E402

PROG = "python -m jobs.sweep"

USAGE = f"""\
usage: {PROG} [--cfg job|hydra|all] [--dry-run] [--debug] [--config-dir DIR] [override ...]

Runs a grid of qlambda runs on Ray and records every run in MLflow. Overrides use Hydra's
syntax; the default reproduces Table 1 of the paper (experiment=table1).

  experiment=smoke | table1 | lambda_beta     a preset (conf/experiment/)
  experiment=beyond | scale                    the learners beyond the paper; ns/step against |S|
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


def report_step(done, standby=None) -> None:
    """The sweep's last step (``report: true``): the report of its parent run, its files under
    the store dir (the cwd stays clean). This process reads the runs and logs the report
    (jobs.report.results, through the store's client); the standby process builds it when
    there is one (jobs.report.standby: its imports are done meanwhile), else this process.
    The runs are recorded: a report that fails is a warning, not the sweep's failure."""
    if not done.sweep.report:
        return
    out_dir = done.store_dir / "reports" / done.parent_run_id
    try:
        from jobs.report import results

        prepared = results.prepare(done.tracking_uri, done.experiment, done.parent_run_id,
                                   out_dir=out_dir)
        built = _built_in_standby(standby, prepared)
        if built is None:
            from jobs.report import table1  # see _main: the report wing's imports

            built = table1.built_for_the_sweep(prepared)
        text, view = built
        results.log(view)
        print(text, file=done.out, flush=True)
    except Exception as exc:  # noqa: BLE001 - the runs are recorded; the report is extra
        print(f"{PROG}: warning: the Table 1 report failed: {one_line(exc)}", file=sys.stderr)


def _built_in_standby(standby, prepared) -> tuple[str, dict] | None:
    """The report built by the standby: (what to print, what to log); None without a
    standby, or with one that could not build it (the report is then built here)."""
    if standby is None:
        return None
    try:
        return standby.report(prepared)
    except StandbyLost:
        return None


def _main(argv: list[str], standby: Standby | None = None) -> int:
    """The command; ``standby`` is a report standby started already (EARLY_STANDBY), closed
    as soon as the sweep turns out not to want it, else at the end."""
    try:
        args = parse_args(argv)
        if args.help:
            print(USAGE, end="")
            return 0
        cfg = compose_config(args.overrides, args.config_dir,
                             with_hydra=args.cfg in ("hydra", "all"))
        if args.cfg:
            return print_cfg(cfg, args.cfg)
        config = resolve(cfg)
        if args.dry_run:
            config["dry_run"] = True
        if args.debug:
            config["debug"] = True
        sweep = parse_sweep(config)
        # The run and report wings are imported once the config is valid: --help, --cfg and
        # bad input answer in about 1 s, without the wings' imports (python -X importtime:
        # scipy.stats 1.1 s, matplotlib 0.9 s, ray 0.4 s; MLflow 3.1 CPU-s off SQLite). The
        # report wing's are done meanwhile in a process of its own, at the lowest priority
        # (jobs.report.standby).
        if not sweep.report or sweep.dry_run:
            if standby is not None:
                standby.close()  # no report: its imports would only take CPU from the sweep
            standby = None
        elif standby is None:
            standby = Standby.start()
        from jobs.run.sweep import run_sweep

        return run_sweep(sweep, then=lambda done: report_step(done, standby))
    finally:
        if standby is not None:
            standby.close()


def main(argv: list[str] | None = None, standby: Standby | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    return cli_errors(lambda args: _main(args, standby), argv, PROG)


if __name__ == "__main__":
    exit_fast(main(standby=EARLY_STANDBY))
