"""The report's standby process, the sweep's side of it: the report's imports done while
the sweep runs.

The report is the sweep's last step, and it began with 2.3 s of imports (pandas, matplotlib,
scipy.stats) on one core while the other idled. So ``python -m jobs.sweep`` starts the
report's process (``python -m jobs.report.standby_serve``) as soon as its config is valid.
That process imports the report wing in a thread at the lowest CPU priority (nice 19: on
Linux a thread's own), so the imports take what the sweep's start leaves idle and next to
nothing from the runs, while its main thread, at normal priority, waits. Once the runs are
recorded, ``Standby.report`` asks it for the report, which it builds exactly as the sweep's
process would (``jobs.report.table1.report_for_sweep``), and returns what it printed.

Wire protocol (one JSON object a line): the process prints ``{"ready": true}`` once the
report wing is imported; it reads one request, ``{"tracking_uri", "experiment",
"parent_run_id", "out_dir"}``, and answers ``{"echo": text}`` or ``{"error": one line}``.
End of stdin (the sweep stopped) ends it. A standby that is not ready when asked (a busy
machine starved its imports) or that fails is dropped, and the sweep builds the report
itself, as before: the standby only ever saves time.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import subprocess
import sys
import time
from pathlib import Path

READY_WAIT_S = 5.0  # how long a report waits for a standby still importing


class StandbyLost(RuntimeError):
    """The standby cannot build the report (not ready, gone, or it answered nonsense)."""


class ReportFailed(RuntimeError):
    """The report itself failed in the standby: the message is its one line."""


class Standby:
    """The sweep's handle on its report process."""

    def __init__(self, proc: subprocess.Popen):
        self.proc = proc
        self.ready = False

    @classmethod
    def start(cls) -> Standby | None:
        """The report process started, or None where it would not help (not Linux: a
        thread's priority is the process's) or could not start."""
        if not sys.platform.startswith("linux"):
            return None
        root = str(Path(__file__).resolve().parents[2])  # the jobs package's own checkout
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            p for p in (root, os.environ.get("PYTHONPATH")) if p))
        try:
            proc = subprocess.Popen([sys.executable, "-m", "jobs.report.standby_serve"],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env,
                                    text=True, bufsize=1)
        except OSError:
            return None
        return cls(proc)

    def report(self, tracking_uri: str, experiment: str, parent_run_id: str,
               out_dir: Path) -> str:
        """The report built in the standby: what it printed. ReportFailed if the report
        failed; StandbyLost if the standby could not build it (the caller builds it)."""
        if not self._wait_ready():
            raise StandbyLost("the report's standby was not ready")
        request = {"tracking_uri": tracking_uri, "experiment": experiment,
                   "parent_run_id": parent_run_id, "out_dir": str(out_dir)}
        try:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.close()
            answer = json.loads(self.proc.stdout.readline() or "null")
        except (OSError, ValueError) as exc:
            raise StandbyLost(f"the report's standby failed: {exc}") from exc
        if not isinstance(answer, dict) or not ({"echo", "error"} & answer.keys()):
            raise StandbyLost(f"the report's standby answered {answer!r}")
        if "error" in answer:
            raise ReportFailed(str(answer["error"]))
        return str(answer["echo"])

    def _wait_ready(self) -> bool:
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
        """Stop the standby (done, or never asked): end of its stdin, which ends one that is
        ready at once; one still importing is killed."""
        with contextlib.suppress(OSError):
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=2.0 if self.ready else 0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        with contextlib.suppress(OSError):
            self.proc.stdout.close()
