"""A WorkerCore with injected faults, for the failure tests (Ray workers import it from tests/).

Which runs fail is read from ``$QLAMBDA_TEST_FAULTS/plan.json`` (set for the workers by the
``ray_local`` fixture): {"raise_always": [key, ...], "raise_once": [...], "exit_once": [...]}.
"once" is remembered by marker files beside the plan, so it holds across actors and their
replacements. No plan file: an ordinary worker.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from jobs.grid import RunSpec
from jobs.worker import WorkerCore


def fault_dir() -> Path:
    return Path(os.environ["QLAMBDA_TEST_FAULTS"])


def set_faults(**faults: list[str]) -> None:
    directory = fault_dir()
    directory.mkdir(parents=True, exist_ok=True)
    for marker in directory.glob("done-*"):
        marker.unlink()
    (directory / "plan.json").write_text(json.dumps(faults))


def _once(kind: str, key: str) -> bool:
    marker = fault_dir() / f"done-{kind}-{key}"
    if marker.exists():
        return False
    marker.touch()
    return True


class FaultyWorker(WorkerCore):
    def run(self, spec_dict):
        key = RunSpec.from_dict(spec_dict).key
        path = fault_dir() / "plan.json"
        plan = json.loads(path.read_text()) if path.exists() else {}
        if key in plan.get("raise_always", []):
            raise RuntimeError(f"injected failure for {key}")
        if key in plan.get("raise_once", []) and _once("raise", key):
            raise RuntimeError(f"injected transient failure for {key}")
        if key in plan.get("exit_once", []) and _once("exit", key):
            os._exit(1)  # the actor's process dies mid-run, as in a segfault or an OOM kill
        return super().run(spec_dict)
