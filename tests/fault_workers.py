"""A WorkerCore with injected faults, for the failure tests (Ray workers import it from tests/).

Which runs fail is read from ``$QLAMBDA_TEST_FAULTS/plan.json`` (set for the workers by the
``ray_local`` fixture): {"raise_always": [key, ...], "raise_once": [...], "exit_once": [...],
"stall_once": [...], "delay_s": 0.5}. "once" is remembered by marker files beside the plan,
so it holds across actors and their replacements. Every run announces itself in
``running-<key>`` (the actor's pid), so a test can SIGKILL the process that runs a given
point; a "stall_once" point then sleeps instead of finishing (the kill lands mid-run), and
"delay_s" stretches every run (a sweep long enough to break the store under it).
"start_delay_s" delays an actor's start (its placement; it announces itself in
``starting-<pid>`` first), "warm_delay_s" its warm-up, and
"compile_error": "<kernel>" makes the warm-up fail as numba would (KernelCompileError). No
plan file: an ordinary worker.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numba

from jobs.run.grid import RunSpec
from jobs.run.worker import WorkerCore
from qlambda import KernelCompileError


def fault_dir() -> Path:
    return Path(os.environ["QLAMBDA_TEST_FAULTS"])


def set_faults(**faults: list[str]) -> None:
    directory = fault_dir()
    directory.mkdir(parents=True, exist_ok=True)
    for marker in [*directory.glob("done-*"), *directory.glob("running-*"),
                   *directory.glob("starting-*")]:
        marker.unlink()
    (directory / "plan.json").write_text(json.dumps(faults))


def _once(kind: str, key: str) -> bool:
    marker = fault_dir() / f"done-{kind}-{key}"
    if marker.exists():
        return False
    marker.touch()
    return True


def _plan() -> dict:
    path = fault_dir() / "plan.json"
    return json.loads(path.read_text()) if path.exists() else {}


class FaultyWorker(WorkerCore):
    def __init__(self):
        super().__init__()
        delay = float(_plan().get("start_delay_s", 0.0))
        if delay:
            (fault_dir() / f"starting-{os.getpid()}").touch()
            time.sleep(delay)

    def warm(self, learners):
        plan = _plan()
        time.sleep(float(plan.get("warm_delay_s", 0.0)))
        if plan.get("compile_error"):
            raise KernelCompileError(f"numba {numba.__version__} could not compile the "
                                     f"{plan['compile_error']} kernel: injected by the test")
        return super().warm(learners)

    def run(self, spec_dict):
        key = RunSpec.from_dict(spec_dict).key
        plan = _plan()
        if key in plan.get("raise_always", []):
            raise RuntimeError(f"injected failure for {key}")
        if key in plan.get("raise_once", []) and _once("raise", key):
            raise RuntimeError(f"injected transient failure for {key}")
        if key in plan.get("exit_once", []) and _once("exit", key):
            os._exit(1)  # the actor's process dies mid-run, as in a segfault or an OOM kill
        if plan:
            (fault_dir() / f"running-{key}").write_text(str(os.getpid()))
        if key in plan.get("stall_once", []) and _once("stall", key):
            time.sleep(600)  # until the test kills this process
        time.sleep(float(plan.get("delay_s", 0.0)))
        return super().run(spec_dict)


def starting_pids() -> set[int]:
    """The pids of the actors that announced their delayed start (start_delay_s)."""
    return {int(p.name.split("-", 1)[1]) for p in fault_dir().glob("starting-*")}


def running_pid(key: str) -> int | None:
    """The pid of the actor process that started the run of ``key`` (None: not yet)."""
    path = fault_dir() / f"running-{key}"
    text = path.read_text().strip() if path.exists() else ""
    return int(text) if text else None
