"""``python -m jobs.nightly [overrides...]``: one nightly reproduction of Table 1, checked.

This module is the command: it composes the night's sweep (jobs.ops.nightly.load), runs it
(jobs.run.sweep), builds its report (jobs.report.table1), and has jobs.ops.nightly compare the
night with the last good one and the paper and record the verdict. jobs/ops/nightly.py says
what counts as a regression.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from jobs import vocab
from jobs.cli import cli_errors
from jobs.errors import CheckFailed, RunsFailed, UserError, one_line
from jobs.ops.nightly import (
    NightReport,
    Options,
    baseline_note,
    compare,
    empty_night,
    find_own_parent,
    load,
    night_from_report,
    night_from_store,
    preflight,
    previous_nightly,
    record,
    summary_markdown,
)
from jobs.report import table1
from jobs.run.sweep import run_sweep
from jobs.run.tracking import Tracker

PROG = "python -m jobs.nightly"

USAGE = f"""usage: {PROG} [--debug] [override ...]

One nightly reproduction: runs the preset (default experiment=table1) as a fresh sweep
tagged {vocab.TAG_NIGHTLY}=<date>, builds Table 1, and compares it with the paper's claims
and with the last successful nightly of the preset in the same store. Exit 0: no
regression; 1: regression (the summary says which); 2: bad input or unreachable services.

Every jobs.sweep override works (experiment=smoke tracking.uri=http://host:5000
cluster.address=auto ...), and:
  nightly.total_tolerance=0.02     fraction a row's total performance may move (a regression:
                                   its paired change significantly beyond it)
  nightly.cpu_tolerance=0.25       fraction a row's CPU time / Q-learning's may grow (likewise)
  nightly.min_cpu_s=0.05           shorter runs (Q-learning's mean CPU s): ratios not compared
  nightly.claims_must_hold=[1,2,3,5,6]  claims that must not FAIL: all, none or [1,5,...]
  nightly.baseline=RUN_ID          compare with this parent run instead of the last good one
  nightly.date=2026-01-31          the date to record (default: today)
  nightly.out_dir=DIR              where the report files go
"""


def run_night(sweep, opts: Options, out=None) -> NightReport | int:
    """Sweep, report, compare, record. Returns the NightReport, or the sweep's exit code if it
    was interrupted."""

    out = out or sys.stdout
    if sweep.dry_run:  # dry_run=true: the runs it would start; nothing to compare
        return run_sweep(sweep, out=out)
    preflight(sweep)
    tracker = Tracker(sweep.tracking)
    baseline = previous_nightly(tracker, sweep.preset, opts.baseline)
    print(f"nightly {opts.date}: preset {sweep.preset}, {len(sweep.specs)} runs; "
          + (f"will compare with nightly {baseline}" if baseline else
             f"no previous successful nightly of preset {sweep.preset} in experiment "
             f"{tracker.experiment_name!r}: will compare with the paper alone"), file=out)
    try:
        code = run_sweep(sweep, out=out)
    except RunsFailed as exc:  # the table will say which runs are missing: a regression
        print(f"{PROG}: {one_line(exc, limit=2000)}", file=sys.stderr)
        code = vocab.EXIT_OK
    if code != vocab.EXIT_OK:
        return code  # interrupted: the sweep said how to resume; nothing to compare
    run_id = find_own_parent(tracker, sweep.sweep_id)
    if run_id is None:
        raise RuntimeError(f"the sweep finished but its parent run (sweep id {sweep.sweep_id}, "
                           f"driver pid {os.getpid()}) is not in {tracker.uri}")
    out_dir = Path(opts.out_dir) if opts.out_dir else (
        tracker.store_dir / "nightly" / f"{opts.date}-{run_id[:8]}")
    night = tonight(tracker, run_id, sweep.sweep_id, opts.date, out_dir)
    previous = night_from_store(tracker.uri, baseline) if baseline else None
    findings = compare(night, previous, opts)
    summary = summary_markdown(night, previous, findings, opts, preset=sweep.preset,
                               experiment=tracker.experiment_name, tracking_uri=tracker.uri,
                               baseline_note=baseline_note(previous))
    (out_dir / "summary.md").write_text(summary, encoding="utf-8")
    record(tracker, run_id, summary, findings, opts, baseline)
    return NightReport(run_id, findings, summary)


def tonight(tracker, run_id: str, sweep_id: str, date: str, out_dir: Path):
    """This night's Table 1 report (written to ``out_dir``, logged to the parent run)."""

    try:
        report = table1.report_for_sweep(tracker.uri, tracker.experiment_name, run_id,
                                         out_dir=out_dir)
        night = night_from_report(report, date)
    except UserError as exc:  # not one run made it into the table: the worst regression
        night = empty_night(run_id, date, sweep_id, str(exc))
    out_dir.mkdir(parents=True, exist_ok=True)
    return night


def _main(argv: list[str]) -> int:
    if any(a in ("-h", "--help") for a in argv):
        print(USAGE, end="")
        return 0
    overrides = [a for a in argv if a != "--debug"]
    unknown = [a for a in overrides if a.startswith("-")]
    if unknown:
        raise UserError(f"unknown option {unknown[0]!r} (see {PROG} --help)")
    sweep, opts = load(overrides)
    # MLflow prints a "View run" link per run to a tracking server: 220 lines of noise here
    os.environ.setdefault("MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT", "true")
    outcome = run_night(sweep, opts)
    if isinstance(outcome, int):
        return outcome
    print(outcome.summary)
    if outcome.regressed:
        n = sum(f.regression for f in outcome.findings)
        raise CheckFailed(f"REGRESSION: {n} finding(s); summary logged to parent run "
                          f"{outcome.run_id} as {vocab.A_NIGHTLY_SUMMARY}")
    return vocab.EXIT_OK


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    return cli_errors(_main, argv, PROG)


if __name__ == "__main__":
    sys.exit(main())
