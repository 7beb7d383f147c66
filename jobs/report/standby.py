"""The report's standby process, the sweep's side of it: the report's imports done while
the sweep runs.

The report is the sweep's last step, and it began with 2.3 s of imports (pandas, matplotlib,
scipy.stats) on one core while the other idled. So ``python -m jobs.sweep`` starts the
report's process (``jobs.report.standby_serve``) as soon as its config is valid.
That process imports the report wing in a thread at the lowest CPU priority (nice 19: on
Linux a thread's own), so the imports take what the sweep's start leaves idle and yield to
the sweep's own process and Ray's, while its main thread, at normal priority, waits. (Ray
runs its workers at nice 15, so beside an actor the imports still get about a third of a
core: their CPU is spent either way, off the path to the first run and the report.)

Once the runs are recorded, the sweep's process reads them for the report
(``jobs.report.results.prepare``: it has MLflow imported; the standby never imports it), and
``Standby.report`` hands that to the standby, which builds the report exactly as the sweep's
process would (``jobs.report.table1.built_for_the_sweep``) and returns what to print and
what to log; the sweep's process logs it (``results.log``).

Wire protocol (one JSON object a line): the process prints ``{"ready": true}`` once the
report wing is imported; it reads one request, ``{"prepared": the results.Prepared,
pickled, base64}``, and answers ``{"echo": text, "log": table1.log_view}`` or
``{"error": one line}``.
End of stdin (the sweep stopped) ends it. A standby that is not ready when asked (a busy
machine starved its imports) or is gone is dropped, and the sweep builds the report itself,
as before; one that fails once asked is the report's failure (a warning): the same build
here would most likely fail the same way.
"""

from __future__ import annotations

import base64
import contextlib
import json
import pickle
import select
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

READY_WAIT_S = 2.0  # how long a report waits for a standby still importing (about what
# importing the report wing here would take: a busy machine starves a nice-19 import)


class StandbyLost(RuntimeError):
    """The standby cannot build the report (not ready, or gone before it was asked): the
    sweep builds it."""


class ReportFailed(RuntimeError):
    """The report failed in the standby, or the standby failed once asked: the message is
    one line."""


class Standby:
    """The sweep's handle on its report process."""

    def __init__(self, proc: subprocess.Popen):
        self.proc = proc
        self.ready = False  # it said so: the report wing is imported
        self.asked = False  # a request went out: from then on it is the standby's report
        self.answered = False

    @classmethod
    def start(cls) -> Standby | None:
        """The report process started, or None where it would not help (not Linux: a
        thread's priority is the process's) or could not start."""
        if not sys.platform.startswith("linux"):
            return None
        # jobs.report.standby_serve's main, from wherever the sweep's own jobs/ is found,
        # else from this checkout (appended last to sys.path: it shadows nothing)
        root = str(Path(__file__).resolve().parents[2])
        bootstrap = ("import sys; sys.path.append(sys.argv[1]); "
                     "from jobs.report.standby_serve import main; main()")
        try:
            proc = subprocess.Popen([sys.executable, "-c", bootstrap, root],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                    bufsize=1)
        except OSError:
            return None
        return cls(proc)

    def report(self, prepared: Any) -> tuple[str, dict]:
        """The report of ``prepared`` (a jobs.report.results.Prepared) built in the standby:
        (what to print once it is logged, what logging it writes). StandbyLost if the
        standby is not ready or gone before it is asked (the caller builds the report);
        ReportFailed if the report failed, or the standby did once asked."""
        if not self._wait_ready():
            raise StandbyLost("the report's standby was not ready")
        request = {"prepared": base64.b64encode(pickle.dumps(prepared)).decode("ascii")}
        try:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.close()
        except OSError as exc:
            raise StandbyLost(f"the report's standby is gone: {exc}") from exc
        self.asked = True
        answer = self._answer()
        self.answered = True
        if "error" in answer:
            raise ReportFailed(str(answer["error"]))
        return str(answer["echo"]), answer["log"]

    def _answer(self) -> dict:
        """The standby's answer to the request. Any failure now is the report's (ReportFailed),
        not a reason to build it again: the same build would most likely fail here too."""
        try:
            answer = json.loads(self.proc.stdout.readline() or "null")
        except (OSError, ValueError) as exc:
            raise ReportFailed(f"the report's process failed: {exc}") from exc
        if not isinstance(answer, dict) or not ("error" in answer or
                                                {"echo", "log"} <= answer.keys()):
            code = self.proc.poll()
            raise ReportFailed("the report's process " + (
                f"exited {code}" if code is not None else f"answered {answer!r}"))
        return answer

    def _wait_ready(self) -> bool:
        """Whether the standby is ready (has said so), waiting READY_WAIT_S at most."""
        deadline = time.monotonic() + READY_WAIT_S
        while not self.ready:
            left = deadline - time.monotonic()
            if left <= 0 or self.proc.poll() is not None:
                return False
            readable, _, _ = select.select([self.proc.stdout], [], [], left)
            if readable:
                line = self.proc.stdout.readline()
                if not line:
                    return False
                with contextlib.suppress(ValueError):
                    self.ready = json.loads(line) == {"ready": True}
        return True

    def close(self) -> None:
        """Stop the standby. One that is ready and not asked ends at the end of its stdin,
        one that answered ends by itself; one still importing, or interrupted building the
        report (Ctrl-C in the sweep), is killed at once."""
        with contextlib.suppress(OSError):
            self.proc.stdin.close()
        ends_itself = self.answered or (self.ready and not self.asked)
        try:
            self.proc.wait(timeout=2.0 if ends_itself else 0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        with contextlib.suppress(OSError):
            self.proc.stdout.close()
