"""An actor's warm-up (jobs.run.worker.WorkerCore.warm) loads the sweep's kernels without the
0.26 CPU-s of scipy.linalg that numba's BLAS probe would import, and leaves BLAS usable:
checked in a fresh interpreter, where numba has loaded nothing yet."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import SMOKE, subprocess_env

SCRIPT = f"""
import json, sys
from jobs.run.config import load_sweep
from jobs.run.worker import WorkerCore, learners_of
core = WorkerCore()
core.warm(learners_of(load_sweep({SMOKE!r}).specs))
seen = {{"arraymath": "numba.np.arraymath" in sys.modules,
         "linalg": "scipy.linalg" in sys.modules,
         "refused": sum(type(f).__name__ == "_Refused" for f in sys.meta_path)}}
import numba, numpy as np
dot = numba.njit(lambda a, b: np.dot(a, b))
seen["dot"] = float(dot(np.arange(3.0), np.arange(3.0)))
print(json.dumps(seen))
"""


def test_an_actors_warm_up_skips_numbas_blas_probe_and_leaves_blas_usable():
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=subprocess_env(),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    seen = json.loads(proc.stdout.splitlines()[-1])
    assert seen["arraymath"], "the warm-up loaded no kernel (numba's array functions unloaded)"
    assert not seen["linalg"], "numba's BLAS probe imported scipy.linalg during the warm-up"
    assert seen["refused"] == 0, "the import of scipy.linalg stays refused after the warm-up"
    assert seen["dot"] == 5.0, "np.dot in a kernel compiled after the warm-up"
