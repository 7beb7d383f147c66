"""The report's standby process, started by the sweep (jobs.report.standby is the sweep's
side, and says why): ``python -m jobs.report.standby_serve``.

It imports the report wing (without MLflow) in a thread at the lowest CPU priority (nice 19;
on Linux a thread's own, so the main thread stays at normal priority), prints
``{"ready": true}``, reads one request line and builds that report from what the sweep read
(jobs.report.table1.built_for_the_sweep), then answers ``{"echo": what to print, "log":
what to log}`` or ``{"error": one line}`` and exits. End of stdin before a request (the
sweep stopped, or died): it exits, quietly.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import pickle
import select
import signal
import sys
import threading

IMPORT_NICE = 19  # the import thread's priority: below everything (Ray's workers: 15)
POLL_S = 0.2  # how often the main thread looks at stdin while the imports run


class Imports(threading.Thread):
    """The report wing's imports, at IMPORT_NICE; what failed, if anything."""

    def __init__(self) -> None:
        super().__init__(name="report-imports", daemon=True)
        self.failed: BaseException | None = None

    def run(self) -> None:
        with contextlib.suppress(OSError):  # this thread only (Linux): the main one stays at 0
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), IMPORT_NICE)
        try:
            import jobs.report.table1  # noqa: F401 - matplotlib, scipy.stats (no MLflow)
        except BaseException as exc:  # noqa: BLE001 - the sweep builds the report then
            self.failed = exc


def wait_for_imports(imports: Imports, stdin) -> bool:
    """Whether the imports are done; False if they failed, or if stdin ended meanwhile
    (nothing but its end can come before we said we are ready)."""
    while imports.is_alive():
        readable, _, _ = select.select([stdin], [], [], POLL_S)
        if readable:
            return False
    return imports.failed is None


def build(request: dict) -> dict:
    """The report of the request's sweep: the answer to send."""
    from jobs.errors import one_line
    from jobs.report import table1

    printed = io.StringIO()
    try:
        prepared = pickle.loads(base64.b64decode(request["prepared"]))
        with contextlib.redirect_stdout(printed):  # anything else printed joins the text
            text, view = table1.built_for_the_sweep(prepared)
        return {"echo": printed.getvalue() + text, "log": view}
    except Exception as exc:  # noqa: BLE001 - the sweep turns it into its warning line
        return {"error": one_line(exc)}


def serve(stdin, wire) -> int:
    """The standby's life on ``stdin`` and ``wire`` (its stdout): 0 when it answered or was
    not asked, 1 when its imports failed (the sweep then builds the report itself)."""
    imports = Imports()
    imports.start()
    if not wait_for_imports(imports, stdin):
        return 1 if imports.failed is not None else 0
    try:
        print(json.dumps({"ready": True}), file=wire, flush=True)
        line = stdin.readline()
        if not line:  # the sweep ended without a report
            return 0
        print(json.dumps(build(json.loads(line))), file=wire, flush=True)
    except BrokenPipeError:  # the sweep is gone: nobody to tell
        return 0
    return 0


def main() -> None:
    # Ctrl-C in the terminal reaches this process too: the sweep decides what it means
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    import numpy  # noqa: F401 - here: threads it starts (BLAS) must not inherit nice 19

    # the wire is a descriptor of its own; fd 1 goes to stderr, so that whatever a library
    # writes there (C code, a subprocess) cannot garble the answer
    wire = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    from jobs.cli import exit_fast

    # and then no garbage collection of the report wing's objects at exit (0.8 s here when
    # it held MLflow and pandas too), which the sweep would otherwise wait for
    exit_fast(serve(sys.stdin, wire))


if __name__ == "__main__":
    main()
