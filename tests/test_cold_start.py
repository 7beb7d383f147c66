"""The path a new user takes: the README's first command, `python -m jobs.sweep
experiment=smoke`, in a fresh directory with no compiled kernel anywhere. It must work the
first time and say that it is compiling (issue 17: it once sat silent for 300 s and failed)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import runs_in, stop_group, subprocess_env

from jobs import vocab

pytestmark = pytest.mark.slow  # a long end-to-end module: first in the queue (conftest.py)

TIMEOUT_S = 300  # a failure should show the output, not hang the suite; expected: ~1 min
SMOKE_RUNS = 6  # 2 mazes x 3 systems x 1 seed


def run_user_command(args: list[str], cwd: Path, env: dict[str, str]) -> tuple[int, str, str]:
    """`python -m jobs.sweep ARGS` in `cwd`; on a timeout, the output so far and exit None."""
    proc = subprocess.Popen([sys.executable, "-m", "jobs.sweep", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        stop_group(proc, timeout=10)
        out, err = proc.communicate()
        return None, out, err + f"\n[killed by the test after {TIMEOUT_S} s]"
    return proc.returncode, out, err


def test_the_smoke_sweep_works_from_a_cold_kernel_cache_in_a_fresh_directory(tmp_path,
                                                                           tmp_store):
    cwd = tmp_path / "fresh"
    cwd.mkdir()
    kernels = tmp_path / "cold-kernel-cache"  # not created: nothing compiled, anywhere
    env = subprocess_env(QLAMBDA_KERNEL_CACHE=str(kernels))

    code, out, err = run_user_command(["experiment=smoke", *tmp_store.overrides], cwd, env)

    shown = f"exit {code}\n--- stdout\n{out[-6000:]}\n--- stderr\n{err[-6000:]}"
    assert code == 0, f"the smoke sweep failed from a cold kernel cache:\n{shown}"
    assert "compiling kernels" in err, f"stderr does not show the compile step:\n{shown}"
    left = sorted(p.name for p in tmp_store.dir.glob("mlflow.db-*"))  # before we open it
    assert not left, f"the command exited with its store open ({left} beside mlflow.db)"
    compiled = list(kernels.glob("kernels-*/**/*.nbi"))
    assert compiled, f"no kernel was written to the cold cache {kernels}:\n{shown}"
    points = runs_in(tmp_store.uri, role=vocab.ROLE_POINT)
    finished = [r for r in points if r.info.status == "FINISHED"]
    assert len(finished) == SMOKE_RUNS, (
        f"{len(finished)} FINISHED runs of {SMOKE_RUNS} in the store "
        f"({len(points)} in all):\n{shown}")
    assert "report: " in out and "claim 1:" in out, f"the sweep printed no report:\n{shown}"
    assert list(cwd.iterdir()) == [], (
        f"the sweep wrote into the cwd although tracking.store_dir is elsewhere: "
        f"{sorted(p.name for p in cwd.iterdir())}")
