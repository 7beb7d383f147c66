"""The errors of every command line (python -m jobs.sweep, jobs.table1, jobs.nightly).

A user who mistypes an override should read one line that names the problem, not a traceback.
Code raises ``UserError`` for anything the user can fix (bad config, no such run, an
unreachable tracking store, a cluster that does not answer), ``SetupError`` for a machine
that cannot run the sweep (kernels numba cannot compile, a local Ray that does not start or
dies), ``CheckFailed`` when the command ran and what it checked failed (runs, a claim under
--strict, a nightly regression) and ``SweepAborted`` for a sweep that could not go on.
``jobs.cli.cli_errors`` is the one place that turns them, and any unexpected exception, into a
single line on stderr and an exit code (jobs.vocab). This module imports nothing: every wing
raises these.
"""

from __future__ import annotations

import os
import sys

DEBUG_ENV = "QLAMBDA_DEBUG"


class UserError(Exception):
    """A problem the user can fix; its message is the whole story (one line, exit 2)."""


class SetupError(Exception):
    """This machine cannot run the sweep: numba cannot compile a kernel, the local Ray did not
    start or died. The message names the cause and the log to read (one line, exit 3)."""


class CheckFailed(Exception):
    """The command ran, and what it checked failed (one line, exit 1)."""


class RunsFailed(CheckFailed):
    """The sweep finished, but these runs failed after their retries."""

    def __init__(self, failed: list[str]):
        super().__init__(f"{len(failed)} run(s) failed: " + "; ".join(failed))
        self.failed = failed


class SweepAborted(Exception):
    """The sweep started but could not go on (e.g. the tracking store stayed unreachable);
    the message says what was kept and how to continue (exit 4)."""


def debug_requested(argv: list[str] | None = None) -> bool:
    argv = sys.argv[1:] if argv is None else argv
    env = os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")
    flags = ("--debug", "debug=true", "debug=True", "debug=1")
    return env or any(a in flags for a in argv)


def one_line(text: str, limit: int = 400) -> str:
    """Collapse a message to a single line (Hydra and YAML messages span several)."""
    line = " ".join(part.strip() for part in str(text).splitlines() if part.strip())
    return line if len(line) <= limit else line[: limit - 3] + "..."
