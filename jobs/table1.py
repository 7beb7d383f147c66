"""``python -m jobs.table1``: Table 1, Figures 4A/4B and 2 and the paper's claims from a sweep
recorded in MLflow (the work is jobs.report.table1's; this module parses the command line,
builds the report and exits).

    python -m jobs.table1                          # the latest sweep of experiment "qlambda"
    python -m jobs.table1 --parent-run RUN_ID --out reports/mine --strict
    python -m jobs.table1 --tracking-uri http://127.0.0.1:5000 --experiment nightly

Exit status: 0, 1 if ``--strict`` and a claim FAILs, 2 on bad input or a store that refuses
(one line on stderr), 3 on an unexpected error (one line too; ``--debug`` shows the
traceback).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from jobs import vocab
from jobs.cli import cli_errors, exit_fast
from jobs.errors import CheckFailed, UserError, one_line

PROG = "python -m jobs.table1"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Table 1, Figures 4A/4B/2 and the paper's claims from a sweep in MLflow.")
    parser.add_argument("--parent-run", metavar="RUN_ID",
                        help="the sweep's parent run (default: the latest sweep)")
    parser.add_argument("--experiment", metavar="NAME",
                        help=f"MLflow experiment (default: {vocab.DEFAULT_EXPERIMENT}, or the "
                             "parent run's)")
    parser.add_argument("--tracking-uri", metavar="URI", default=None,
                        help="MLflow tracking URI (default: $MLFLOW_TRACKING_URI, else "
                             f"{vocab.default_tracking_uri()})")
    parser.add_argument("--out", metavar="DIR",
                        help="where to write the files (default: <store dir>/reports/<parent "
                             "run id> beside a local SQLite store, else reports/<parent run id>)")
    parser.add_argument("--strict", action="store_true",
                        help="exit 1 if a claim FAILs (INCONCLUSIVE and N/A are not failures)")
    parser.add_argument("--accept-code-versions", action="store_true",
                        help="average in runs from another code version when their results "
                             "version matches (they are still listed)")
    parser.add_argument("--rerun-timings", action="store_true", default=None,
                        help="re-time here the runs in the table that another code version or "
                             "host timed (default: as the sweep's rerun_timings says)")
    parser.add_argument("--no-log", action="store_true",
                        help="write the files only; do not log them to the parent run")
    parser.add_argument("--debug", action="store_true",
                        help="show tracebacks instead of one-line errors (or QLAMBDA_DEBUG=1)")
    return parser.parse_args(argv)


def _main(argv: list[str]) -> int:
    args = parse_args(argv)
    # The report wing is imported once the arguments parse: --help and a bad flag answer in
    # about 1 s, without the wing's imports (python -X importtime: scipy.stats 1.1 s,
    # matplotlib 0.9 s; MLflow 3.1 CPU-s where the store is not the local SQLite file).
    from jobs.report import table1
    from jobs.run.sqlstore import is_store_error

    tracking_uri = args.tracking_uri or vocab.default_tracking_uri()
    experiment = args.experiment or (None if args.parent_run else vocab.DEFAULT_EXPERIMENT)
    try:
        report = table1.report_for_sweep(tracking_uri, experiment, args.parent_run,
                                         out_dir=args.out, log=not args.no_log, echo=True,
                                         accept_code_versions=args.accept_code_versions,
                                         rerun_timings=args.rerun_timings)
    except Exception as err:
        if not isinstance(err, OSError) and not is_store_error(err):
            raise  # a bug, not the store refusing
        raise UserError(f"{type(err).__name__}: {one_line(err)}") from err  # the user's to fix
    if args.strict and report.failed_claims:
        numbers = ", ".join(str(c.number) for c in report.failed_claims)
        raise CheckFailed(f"--strict: claim(s) {numbers} FAILED")
    return vocab.EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    return cli_errors(_main, argv, PROG)


if __name__ == "__main__":
    exit_fast(main())
