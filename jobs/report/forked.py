"""Calls run by a forked child while the caller goes on: a report's figures drawn on the other
core.

The report is a sweep's last step, on one core while the other idles (1.2 s for Table 1,
0.8 s of it five figures). ``Forked(calls)`` forks a child that runs ``calls`` (each returns
bytes: a PNG) and hands back what they made; ``results()`` collects it. It forks only where
that is safe and can help: a POSIX fork, no other Python thread in the process (a lock one
holds would stay locked in the child), more than one core. Otherwise, and whenever the child
fails (an exception, a signal, an answer that is not what was asked, no answer within
``CHILD_TIMEOUT_S``), the caller runs the calls itself, so the figures are the same either
way.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import threading
import time
from collections.abc import Callable, Mapping

CHILD_TIMEOUT_S = 60.0  # a child that has not answered by then is killed, its calls redone


def can_fork() -> bool:
    return (hasattr(os, "fork") and threading.active_count() == 1
            and (os.cpu_count() or 1) > 1)


class Forked:
    def __init__(self, calls: Mapping[str, Callable[[], bytes]]):
        self.calls = dict(calls)
        self.pid: int | None = None
        self.fd: int | None = None
        if self.calls and can_fork():
            self._fork()

    def _fork(self) -> None:
        read, write = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: its calls, pickled down the pipe, then out without cleanup
            code = 1
            try:
                os.close(read)
                data = pickle.dumps({name: call() for name, call in self.calls.items()})
                with os.fdopen(write, "wb") as pipe:
                    pipe.write(data)
                code = 0
            finally:
                os._exit(code)  # no atexit handlers, no flushing of the parent's buffers
        os.close(write)
        self.pid, self.fd = pid, read

    def results(self) -> dict[str, bytes]:
        """What each call returned: the child's answer, or, if it has none, the calls run
        here."""
        made = self._collect() if self.pid is not None else None
        if made is None:
            made = {name: call() for name, call in self.calls.items()}
        return made

    def _collect(self) -> dict[str, bytes] | None:
        chunks, deadline = [], time.monotonic() + CHILD_TIMEOUT_S
        try:
            while (left := deadline - time.monotonic()) > 0:
                if not select.select([self.fd], [], [], left)[0]:
                    break
                chunk = os.read(self.fd, 1 << 20)
                if not chunk:  # the child closed the pipe: done, or dead
                    break
                chunks.append(chunk)
        finally:
            os.close(self.fd)
        status = self._reap(finished=time.monotonic() < deadline)
        if status != 0:
            return None
        try:
            made = pickle.loads(b"".join(chunks))
        except Exception:  # noqa: BLE001 - a broken answer: the calls are redone here
            return None
        if not isinstance(made, dict) or made.keys() != self.calls.keys():
            return None
        return made

    def _reap(self, finished: bool) -> int:
        """The child's exit status (0: it answered), killing it first if it ran out of time."""
        if not finished:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, 9)
        _, status = os.waitpid(self.pid, 0)
        return status
