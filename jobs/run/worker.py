"""The Ray actor that runs runs: one per core, kernels warmed once, mazes cached.

``WorkerCore`` is a plain class (testable without Ray); ``actor_class`` wraps it (or a
subclass) as a Ray actor with ``num_cpus=1``. Actors never talk to MLflow: they get a plain
RunSpec dict and return a plain dict, and the driver records it. That keeps the SQLite
store single-writer, and a worker on a cluster node needs no access to the tracking server.

An actor's life: placed (``ready``: its process is up, which is all that
``cluster.start_timeout_s`` bounds), then warmed (``warm``: the kernels of the sweep's
learners, loaded from the kernel cache, or compiled by the first actor of a node while the
others wait on the cache's lock and then load), then runs.
"""

from __future__ import annotations

import contextlib
import importlib.abc
import os
import socket
import sys
import time
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import ray

import qlambda
from jobs.run.grid import RunSpec
from qlambda.compile import modules
from qlambda.learners import OPTIONS

MAZE_CACHE = 64  # mazes kept per actor: Table 1 has 20, each used by 11 systems

Learners = list[tuple[str, dict[str, Any]]]


def learner_of(spec: RunSpec) -> tuple[str, dict[str, Any]]:
    """(learner name, its options) of a run: what selects its kernels."""
    return spec.algorithm, {k: v for k, v in spec.run_kwargs().items() if k in OPTIONS}


def learners_of(specs: Iterable[RunSpec]) -> Learners:
    """One (name, options) per distinct kernel module the runs need (q, pw, fast for Table 1)."""
    distinct: dict[tuple, tuple[str, dict[str, Any]]] = {}
    for spec in specs:
        name, options = learner_of(spec)
        distinct.setdefault((name, tuple(sorted(options.items()))), (name, options))
    return [(name, dict(options)) for name, options in modules(distinct.values()).values()]


class WorkerCore:
    def __init__(self) -> None:
        # nothing is compiled here: the placement of an actor is timed on its own, the
        # kernels are warmed by a call of their own (warm)
        self._mazes: dict[tuple, Any] = {}
        self.identity = {"host": socket.gethostname(), "pid": os.getpid()}

    def ready(self) -> dict[str, Any]:
        return self.identity

    def warm(self, learners: Iterable[tuple[str, Mapping[str, Any]]]) -> float:
        """Compile or load the kernels of `learners` ((name, options) pairs); the seconds
        spent compiling or waiting for another process's compile (0: loaded). A kernel that
        does not compile raises qlambda.KernelCompileError."""
        with without_blas_probe():
            return qlambda.warm_up(list(learners), step_api=False)

    def maze(self, spec: RunSpec):
        key = tuple(sorted(spec.maze_kwargs().items()))
        maze = self._mazes.get(key)
        if maze is None:
            if len(self._mazes) >= MAZE_CACHE:
                self._mazes.pop(next(iter(self._mazes)))
            maze = self._mazes[key] = qlambda.generate_maze(**spec.maze_kwargs())
        return maze

    def run(self, spec_dict: dict[str, Any]) -> dict[str, Any]:
        """Run one grid point; the returned dict is what the driver logs (and spools)."""
        spec = RunSpec.from_dict(spec_dict)
        maze = self.maze(spec)
        # a no-op after warm; else (a learner warm was not told of) outside the timed run
        qlambda.warm_up([learner_of(spec)], step_api=False)
        started = time.perf_counter()
        result = qlambda.run_one(maze, **spec.run_kwargs())
        return {
            # the worker's own key: differs from the driver's if the node runs another
            # RESULTS_VERSION of qlambda, which the driver refuses to record
            "key": spec.key,
            "result": result.to_dict(),
            "shortest_path": int(maze.shortest_path),
            "optimum": float(maze.optimum(window=spec.final_window, goal_reward=spec.goal_reward,
                                          step_reward=spec.step_reward)),
            "worker": self.identity,
            "wall_s": time.perf_counter() - started,
        }


class _Refused(importlib.abc.MetaPathFinder):
    def __init__(self, name: str):
        self.name = name

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> None:
        if fullname == self.name:
            raise ModuleNotFoundError(f"{fullname}: not while numba loads (worker.py)",
                                      name=fullname)


@contextlib.contextmanager
def without_blas_probe() -> Iterator[None]:
    """While this lasts, scipy.linalg cannot be imported, if numba has not yet loaded its
    array functions. Loading them (the first kernel an actor loads) imports scipy.linalg
    only to learn whether np.convolve and np.correlate may call BLAS: 0.26 CPU-s of each
    actor's start, for functions no qlambda kernel calls. Without it numba gives those two
    its own loops; whatever else needs BLAS (np.dot, ...) imports scipy.linalg when it is
    compiled, as always, and so does any later import."""
    if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
        yield
        return
    refused = _Refused("scipy.linalg")
    sys.meta_path.insert(0, refused)
    try:
        yield
    finally:
        sys.meta_path.remove(refused)


def actor_class(cls: type = WorkerCore, spread: bool = False):
    """``cls`` as a Ray actor of one CPU; the driver replaces dead actors itself. The code
    shipped with ``cluster.ship_code=true`` is the job's runtime env (executor.shipped_code)."""
    options: dict[str, Any] = {"num_cpus": 1, "max_restarts": 0, "max_task_retries": 0}
    if spread:  # on a cluster: over its nodes, not packed onto the head
        options["scheduling_strategy"] = "SPREAD"
    return ray.remote(**options)(cls)
