"""qlambda: Wiering & Schmidhuber's Fast Q(lambda) (ECML'98), exact and compiled.

The pure core: mazes, learners and the paper's experiment loop. It imports neither Ray,
MLflow nor Hydra; jobs/ wires it to them.
"""

from . import _cache  # noqa: F401  (first: numba's cache for this package, before any kernel)
from .compile import warm_up
from .experiment import RESULTS_VERSION, RunResult, Schedule, run_learner, run_one
from .jit import KernelCompileError
from .learners import REGISTRY, Learner, make_learner
from .maze import ACTION_NAMES, Maze, generate_maze, generate_mazes, shortest_path

__version__ = "0.1.0"
ALGORITHMS = tuple(REGISTRY)

__all__ = [
    "ACTION_NAMES", "ALGORITHMS", "KernelCompileError", "Learner", "Maze", "REGISTRY",
    "RESULTS_VERSION", "RunResult", "Schedule", "generate_maze", "generate_mazes",
    "make_learner", "run_learner", "run_one", "shortest_path", "warm_up",
]
