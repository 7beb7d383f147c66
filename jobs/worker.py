"""The Ray actor that runs runs: one per core, kernels warmed once, mazes cached.

``WorkerCore`` is a plain class (testable without Ray); ``actor_class`` wraps it (or a
subclass) as a Ray actor with ``num_cpus=1``. Actors never talk to MLflow: they get a plain
RunSpec dict and return a plain dict, and the driver records it. That keeps the SQLite
store single-writer, and a worker on a cluster node needs no access to the tracking server.
"""

from __future__ import annotations

import os
import socket
import time
from typing import Any

import qlambda
from jobs.grid import RunSpec

MAZE_CACHE = 64  # mazes kept per actor: Table 1 has 20, each used by 11 systems


class WorkerCore:
    def __init__(self) -> None:
        # the compiled kernels now, not inside the first timed run (numba's on-disk cache
        # makes this well under a second after the first compile)
        qlambda.warm_up()
        self._mazes: dict[tuple, Any] = {}
        self.identity = {"host": socket.gethostname(), "pid": os.getpid()}

    def ready(self) -> dict[str, Any]:
        return self.identity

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


def actor_class(cls: type = WorkerCore, ship_code: bool = False, spread: bool = False):
    """``cls`` as a Ray actor of one CPU; the driver replaces dead actors itself."""
    import ray

    options: dict[str, Any] = {"num_cpus": 1, "max_restarts": 0, "max_task_retries": 0}
    if spread:  # on a cluster: over its nodes, not packed onto the head
        options["scheduling_strategy"] = "SPREAD"
    if ship_code:  # for clusters whose nodes do not have qlambda installed
        import jobs

        options["runtime_env"] = {"py_modules": [qlambda, jobs]}
    return ray.remote(**options)(cls)
