"""The report's standby process: ``python -m jobs.report.standby_serve``, started by the sweep
(jobs.report.standby is the sweep's side, and says why).

It imports the report wing in a thread at the lowest CPU priority (nice 19; on Linux a
thread's own, so the main thread stays at normal priority), prints ``{"ready": true}``, reads
one request line and builds that report (jobs.report.table1.report_for_sweep), then answers
``{"echo": what it printed}`` or ``{"error": one line}`` and exits at once. End of stdin
before a request (the sweep stopped): it exits.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import sys
import threading

IMPORT_NICE = 19  # the import thread's priority: idle time only, nearly


def _import_report_wing() -> None:
    with contextlib.suppress(OSError):  # this thread only (Linux): the main one stays at 0
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), IMPORT_NICE)
    import jobs.report.table1  # noqa: F401 - pandas, matplotlib, scipy.stats, MLflow


def serve(stdin=sys.stdin, stdout=sys.stdout) -> int:
    # Ctrl-C in the terminal reaches this process too: the sweep decides what it means
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    importer = threading.Thread(target=_import_report_wing, name="report-imports")
    importer.start()
    importer.join()
    print(json.dumps({"ready": True}), file=stdout, flush=True)
    line = stdin.readline()
    if not line:  # the sweep ended without a report
        return 0
    request = json.loads(line)
    from jobs.errors import one_line
    from jobs.report import table1

    echo = io.StringIO()
    try:
        with contextlib.redirect_stdout(echo):  # stdout is the wire; anything printed joins
            table1.report_for_sweep(request["tracking_uri"], request["experiment"],
                                    request["parent_run_id"], out_dir=request["out_dir"],
                                    echo=echo)
        answer = {"echo": echo.getvalue()}
    except Exception as exc:  # noqa: BLE001 - the sweep turns it into its warning line
        answer = {"error": one_line(exc)}
    print(json.dumps(answer), file=stdout, flush=True)
    return 0


def main() -> None:
    from jobs.cli import exit_now

    # the report is written and logged: no teardown of the report wing (0.8 s here: MLflow,
    # pandas, matplotlib), which the sweep would otherwise wait for
    exit_now(serve())


if __name__ == "__main__":
    main()
