"""Figure 2 of the paper: the worst-case number of Q-value updates per time step.

Worst case = every SAP occurs once. We drive the real learners (``qlambda.make_learner``)
with such a stream: state t is visited at step t only, moves to the fresh state t + 1 with
reward -1, never terminal, and the action cycles through |A| = 5 actions. The count of a
step is the increase of the learner's ``updates`` counter over its ``update`` call (which
also brings Q(s_t, .) up to date, the Local Updates of action selection).

The paper's expectations: PW touches every SAP of its history list, |H| + 1 updates, and
|H| rises by one per step until the oldest trace (γλ)^k falls below ε, i.e. toward
log ε / log γλ. Fast Q(λ) costs about 2|A| + 3 on average: |A| Local Updates for action
selection in s_t, |A| for V(s_{t+1}), the chosen SAP, and about 2 for the occasional
rescaling sweeps (each SAP is swept about twice before its trace falls below ε_m), whose
spikes the average hardly feels. Our counter counts the chosen SAP twice (its Local Update
and line 7 of Global Update), so it reads 2|A| + 4 where the paper says 2|A| + 3.
As in the paper, Fast Q(λ) rescales by sweeping H (``rescale="sweep"``; the core's default
rescales each state lazily, when it is next updated, and has no sweeps to show), ε_m = ε =
1e-6 and a SAP leaves H once its trace falls below ε_m (``trace_floor`` = ε; the core's
default keeps traces one rescale longer, for exactness).

Beyond the paper (issue 19), a panel of its own (``worst_case_beyond``): Fast Watkins Q(λ),
Fast Sarsa(λ) and true online Sarsa(λ) on the same stream, beside Fast Q(λ). The stream's
next action a_{t+1} (which Sarsa's target and Watkins' cut need) is (t + 1) mod |A|; every
Q-value of the fresh state s_{t+1} is equal, so every action there is greedy (a tie counts
as greedy) and Watkins never cuts: its worst case. These learners rescale lazily, each
state when it is next updated (the core's only way for them), so they have no sweeps: at
most 2|A| + 2 updates a step.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import qlambda
from jobs.provenance import package_version

# Figure 2 depends on no sweep, only on the code: it is made once per version of the code
# and kept beside it, as numba keeps the kernels (a report no longer reloads the kernels
# and redraws it: 2 of the 14 s jobs.table1 took over 1,000 runs)
CACHE_DIR = Path(__file__).resolve().parent / "__pycache__"

LAMBDAS = (0.7, 0.9, 0.99)
N_ACTIONS = 5
EPSILON = 1e-6  # the paper's accuracy for Figure 2: PW's cutoff and Fast Q(λ)'s ε_m
GAMMA = 0.99  # the maze experiment's discount (NOTES.md §3); Figure 2's is not legible
STEPS = 1500  # long enough for PW Q(0.99) (plateau near 687 steps) and a few Fast sweeps
BEYOND = ("fast", "watkins", "sarsa", "true_online_sarsa")  # the panel beyond the paper


@dataclass(frozen=True)
class Counts:
    algorithm: str
    lam: float
    per_step: np.ndarray  # Q-value updates at each step

    @property
    def mean(self) -> float:
        return float(self.per_step.mean())


def pw_plateau(lam: float, gamma: float = GAMMA, epsilon: float = EPSILON) -> float:
    """log ε / log γλ: how many steps a trace of PW lives, the limit of |H|."""
    return math.log(epsilon) / math.log(gamma * lam)


def fast_average(n_actions: int = N_ACTIONS) -> int:
    """The paper's average cost of Fast Q(λ): 2|A| + 3 updates per step."""
    return 2 * n_actions + 3


def count_updates(algorithm: str, lam: float, *, steps: int = STEPS,
                  n_actions: int = N_ACTIONS, gamma: float = GAMMA,
                  epsilon: float = EPSILON) -> Counts:
    """Updates per step of the real learner on a never-repeating experience stream."""
    learner = qlambda.make_learner(algorithm, steps + 1, n_actions, gamma=gamma, lam=lam,
                                   cutoff=epsilon, rescale_threshold=epsilon,
                                   trace_floor=epsilon, rescale="sweep")
    per_step = np.zeros(steps, dtype=np.int64)
    for t in range(steps):
        before = learner.updates
        learner.update(t, t % n_actions, -1.0, t + 1, False, a_next=(t + 1) % n_actions)
        per_step[t] = learner.updates - before
    return Counts(algorithm, lam, per_step)


def worst_case(lambdas=LAMBDAS, *, steps: int = STEPS, n_actions: int = N_ACTIONS,
               gamma: float = GAMMA, epsilon: float = EPSILON) -> list[Counts]:
    """PW and Fast Q(λ) at each λ: the data of Figure 2."""
    return [count_updates(algorithm, lam, steps=steps, n_actions=n_actions, gamma=gamma,
                          epsilon=epsilon)
            for algorithm in ("pw", "fast") for lam in lambdas]


def worst_case_beyond(lambdas=LAMBDAS, *, steps: int = STEPS, n_actions: int = N_ACTIONS,
                      gamma: float = GAMMA, epsilon: float = EPSILON) -> list[Counts]:
    """Fast Q(λ) and the learners beyond the paper at each λ: the data of the beyond panel."""
    return [count_updates(algorithm, lam, steps=steps, n_actions=n_actions, gamma=gamma,
                          epsilon=epsilon)
            for algorithm in BEYOND for lam in lambdas]


def code_key(*extra: bytes | str) -> str:
    """A hash of what Figure 2 is made from: the core's sources (the learners it counts), this
    module, the numeric packages' versions and ``extra`` (the drawing code): any change
    makes another key. Reads the sources without importing the core."""
    digest = hashlib.sha256()
    spec = importlib.util.find_spec("qlambda")
    roots = [Path(p) for p in (spec.submodule_search_locations or [])] if spec else []
    sources = sorted(p for root in roots for p in root.rglob("*.py"))
    for part in (*sources, Path(__file__)):
        digest.update(str(part.name).encode() + b"\0" + part.read_bytes())
    for package in ("numpy", "numba"):
        digest.update(package_version(package).encode())
    for part in extra:
        digest.update(part if isinstance(part, bytes) else part.encode())
    return digest.hexdigest()[:20]


def cached(name: str, make: Callable[[], bytes], directory: Path | None = None) -> bytes:
    """The bytes in ``directory/name`` if they are there, else ``make()``, kept there for the
    next time (atomically; an unwritable directory just means making them every time)."""
    path = (directory or CACHE_DIR) / name
    try:
        return path.read_bytes()
    except OSError:
        pass
    data = make()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, delete=False) as tmp:
            tmp.write(data)
        os.replace(tmp.name, path)
    except OSError:
        pass
    return data

