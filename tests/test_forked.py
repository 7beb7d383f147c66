"""jobs.report.forked: calls run in a forked child come back as if run here; a child that
fails in any way costs only the time it saved (the calls are run here); with another Python
thread about, nothing forks. Each case runs in a fresh interpreter: a pytest worker has
threads of its own."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from conftest import subprocess_env

PRELUDE = """
import json, os, threading
from jobs.report import forked
here = os.getpid()
def pid_of_caller():
    return str(os.getpid()).encode()
"""


def run(body: str) -> dict:
    code = textwrap.dedent(PRELUDE) + textwrap.dedent(body)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=subprocess_env(), timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_the_calls_run_in_a_child_and_come_back():
    got = run("""
        job = forked.Forked({"a": pid_of_caller, "b": lambda: b"x" * 3_000_000})
        made = job.results()
        print(json.dumps({"a": made["a"].decode(), "b": len(made["b"]), "here": here}))
    """)
    assert got["a"] != str(got["here"]), "the call ran here, not in a child"
    assert got["b"] == 3_000_000, "a large answer must come back whole"


def test_a_child_that_fails_or_dies_leaves_the_calls_to_the_caller():
    got = run("""
        def fails_in_child():
            if os.getpid() != here:
                raise RuntimeError("only in the child")
            return b"ok"
        def dies_in_child():
            if os.getpid() != here:
                os.kill(os.getpid(), 9)
            return b"ok"
        print(json.dumps({
            "raised": forked.Forked({"a": fails_in_child, "b": pid_of_caller}).results()["b"]
                .decode(),
            "killed": forked.Forked({"a": dies_in_child}).results()["a"].decode(),
            "here": here}))
    """)
    assert got["raised"] == str(got["here"]), "after a failed child the calls run here"
    assert got["killed"] == "ok"


def test_a_child_that_does_not_answer_in_time_is_killed_and_its_calls_redone():
    got = run("""
        import time
        forked.CHILD_TIMEOUT_S = 0.5
        def hangs_in_child():
            if os.getpid() != here:
                time.sleep(60)
            return b"ok"
        started = time.monotonic()
        made = forked.Forked({"a": hangs_in_child}).results()
        print(json.dumps({"a": made["a"].decode(), "s": time.monotonic() - started}))
    """)
    assert got["a"] == "ok" and got["s"] < 30, got


def test_with_another_python_thread_nothing_forks():
    got = run("""
        stop = threading.Event()
        threading.Thread(target=stop.wait, daemon=True).start()
        made = forked.Forked({"a": pid_of_caller}).results()
        stop.set()
        print(json.dumps({"a": made["a"].decode(), "here": here}))
    """)
    assert got["a"] == str(got["here"]), "a process with threads must not fork"
