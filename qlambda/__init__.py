"""qlambda: Wiering & Schmidhuber's Fast Q(lambda) (ECML'98), exact and compiled.

The pure core: mazes, learners and the paper's experiment loop. It imports neither Ray,
MLflow nor Hydra; jobs/ wires it to them.
"""

from . import _cache  # noqa: F401  (first: points numba's cache at this source's folder)
from .experiment import RESULTS_VERSION, RunResult, Schedule, run_learner, run_one, warm_up
from .learners import KINDS, Learner, make_learner
from .maze import ACTION_NAMES, Maze, generate_maze, generate_mazes, shortest_path

__version__ = "0.1.0"
ALGORITHMS = tuple(KINDS)

__all__ = [
    "ACTION_NAMES", "ALGORITHMS", "KINDS", "Learner", "Maze", "RESULTS_VERSION", "RunResult",
    "Schedule", "generate_maze", "generate_mazes", "make_learner", "run_learner", "run_one",
    "shortest_path", "warm_up",
]
