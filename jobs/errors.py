"""One-line errors for the command line.

A user who mistypes an override should read one line that names the problem, not a traceback.
Code raises ``UserError`` for anything the user can fix (bad config, unreachable tracking
store, cluster that does not answer) and ``SetupError`` for a machine that cannot run the
sweep (kernels numba cannot compile, a local Ray that does not start or dies);
``cli_errors`` turns them, and any unexpected exception, into a single line on stderr and an
exit code. ``debug=true`` on the command line, ``--debug``
or the env QLAMBDA_DEBUG=1 shows the traceback instead.
"""

from __future__ import annotations

import os
import sys
import traceback
from collections.abc import Callable

EXIT_OK = 0
EXIT_RUNS_FAILED = 1  # the sweep ran, but some runs failed (they are listed)
EXIT_USAGE = 2  # bad input: nothing was started, nothing written
EXIT_INTERNAL = 3  # a bug, or an environment that cannot run the sweep (SetupError)
EXIT_SIGINT = 130  # interrupted (Ctrl-C); the next invocation resumes
EXIT_SIGTERM = 143

DEBUG_ENV = "QLAMBDA_DEBUG"


class UserError(Exception):
    """A problem the user can fix; its message is the whole story (one line)."""


class SetupError(Exception):
    """This machine cannot run the sweep: numba cannot compile a kernel, the local Ray did not
    start or died. The message names the cause and the log to read (one line, exit 3)."""


class RunsFailed(Exception):
    """The sweep finished, but these runs failed after their retries."""

    def __init__(self, failed: list[str]):
        super().__init__(f"{len(failed)} run(s) failed: " + "; ".join(failed))
        self.failed = failed


def debug_requested(argv: list[str] | None = None) -> bool:
    argv = sys.argv[1:] if argv is None else argv
    env = os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")
    flags = ("--debug", "debug=true", "debug=True", "debug=1")
    return env or any(a in flags for a in argv)


def one_line(text: str, limit: int = 400) -> str:
    """Collapse a message to a single line (Hydra and YAML messages span several)."""
    line = " ".join(part.strip() for part in str(text).splitlines() if part.strip())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def cli_errors(main: Callable[[list[str]], int], argv: list[str], prog: str) -> int:
    """Run ``main(argv)``; map every exception to a one-line message and an exit code."""
    debug = debug_requested(argv)
    try:
        return main(argv)
    except UserError as exc:
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except SetupError as exc:
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {one_line(exc, limit=1000)}", file=sys.stderr)
        return EXIT_INTERNAL
    except RunsFailed as exc:
        print(f"{prog}: {one_line(exc, limit=4000)}", file=sys.stderr)
        return EXIT_RUNS_FAILED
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


class SweepAborted(Exception):
    """The sweep started but could not go on (e.g. the tracking store stayed unreachable);
    the message says what was kept and how to continue."""


EXIT_ABORTED = 4
