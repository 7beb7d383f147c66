"""qlambda: Wiering & Schmidhuber's Fast Q(lambda) (ECML'98), exact and compiled.

The pure core: mazes, learners and the paper's experiment loop. It imports neither Ray,
MLflow nor Hydra; jobs/ wires it to them.

``import qlambda`` does not import numba: the registry, the mazes and the run records are
plain Python, and a sweep's driver and its report need nothing more (numba's import is most
of a second of CPU). The compiled part (``warm_up``, ``run_one``, ``run_learner``,
``make_learner``, ``Learner``) is imported when first used.
"""

from .errors import KernelCompileError
from .learners import REGISTRY
from .maze import ACTION_NAMES, Maze, generate_maze, generate_mazes, shortest_path
from .results import RESULTS_VERSION, RunResult, Schedule

__version__ = "0.1.0"
ALGORITHMS = tuple(REGISTRY)

_COMPILED = {"warm_up": "compile", "run_learner": "experiment", "run_one": "experiment",
             "Learner": "learners.learner", "make_learner": "learners.learner"}


def __getattr__(name: str):
    if name in _COMPILED:
        import importlib
        return getattr(importlib.import_module(f"{__name__}.{_COMPILED[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_COMPILED})


__all__ = [
    "ACTION_NAMES", "ALGORITHMS", "KernelCompileError", "Learner", "Maze", "REGISTRY",
    "RESULTS_VERSION", "RunResult", "Schedule", "generate_maze", "generate_mazes",
    "make_learner", "run_learner", "run_one", "shortest_path", "warm_up",
]
