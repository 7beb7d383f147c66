"""The one place where an error becomes what a command line shows: one line on stderr and an
exit code (jobs.vocab), for python -m jobs.sweep, jobs.table1 and jobs.nightly alike.
``debug=true`` on the command line, ``--debug`` or the env QLAMBDA_DEBUG=1 shows the
traceback as well."""

from __future__ import annotations

import gc
import sys
import traceback
from collections.abc import Callable
from typing import NoReturn

from jobs.errors import (
    DEBUG_ENV,
    CheckFailed,
    SetupError,
    SweepAborted,
    UserError,
    debug_requested,
    one_line,
)
from jobs.vocab import EXIT_ABORTED, EXIT_FAILED, EXIT_INTERNAL, EXIT_SIGINT, EXIT_USAGE


def cli_errors(main: Callable[[list[str]], int], argv: list[str], prog: str) -> int:
    """Run ``main(argv)``; map every exception to a one-line message and an exit code."""
    debug = debug_requested(argv)
    try:
        return main(argv)
    except (UserError, SetupError) as exc:  # the user's to fix (2), or this machine's (3)
        if debug:
            traceback.print_exc()
        setup = isinstance(exc, SetupError)
        print(f"{prog}: error: {one_line(exc, limit=1000 if setup else 400)}", file=sys.stderr)
        return EXIT_INTERNAL if setup else EXIT_USAGE
    except CheckFailed as exc:
        print(f"{prog}: {one_line(exc, limit=4000)}", file=sys.stderr)
        return EXIT_FAILED
    except SweepAborted as exc:
        if debug:
            traceback.print_exc()
        print(f"{prog}: aborted: {one_line(exc, limit=2000)}", file=sys.stderr)
        return EXIT_ABORTED
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_SIGINT
    except Exception as exc:  # noqa: BLE001 - the CLI boundary: anything else is one line too
        if debug:
            traceback.print_exc()
        hint = "" if debug else f" (set {DEBUG_ENV}=1 or pass debug=true for the traceback)"
        print(f"{prog}: internal error: {type(exc).__name__}: {one_line(exc)}{hint}",
              file=sys.stderr)
        return EXIT_INTERNAL


def exit_fast(code: int) -> NoReturn:
    """Exit without the interpreter's last garbage collection, which walks every object the
    command made (1.1 s after a sweep here, with MLflow, Ray, numba, pandas and matplotlib
    loaded: 0.1 s without it); the OS frees them at once. Only that walk is skipped: threads
    are joined, atexit handlers run, files are closed as usual. MLflow's SQLite engines are
    closed first, explicitly: what sits in reference cycles is no longer collected at exit,
    and the last connection's close folds the WAL into the store file."""
    close_sqlite_engines()
    gc.freeze()
    sys.exit(code)


def close_sqlite_engines() -> None:
    """Close MLflow's SQL engines of this process (jobs.run.sqlstore.dispose_engines), if
    jobs.run.sqlstore, through which the commands open them, is loaded: importing it here
    would import MLflow."""
    sqlstore = sys.modules.get("jobs.run.sqlstore")
    if sqlstore is None:
        return
    try:
        sqlstore.dispose_engines()
    except Exception:  # noqa: BLE001 - closing at exit: nothing left to tell
        pass
