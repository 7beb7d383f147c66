"""Compiling the kernels: once per code version and machine, by one process at a time.

``warm_up`` compiles (or loads from the disk cache, qlambda/_cache.py) the kernels of the
learners asked for, on a throwaway 4x4 maze, so that no run's CPU time includes
compilation. Processes sharing a cache (a sweep's driver and its actors, the actors of a
node, a test suite's subprocesses) take a file lock around a compile: the first compiles,
the others wait and then load what it wrote, instead of compiling the same kernels side by
side (twice the memory, no gain). A compile that fails raises ``KernelCompileError``, one
line that names numba and the kernel.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Iterable, Mapping
from types import ModuleType
from typing import Any

import numpy as np

from . import _cache
from .learners import REGISTRY, entry, options_of
from .maze import generate_maze

TINY = dict(index=0, size=4, blocked=0.0)
TINY_OPTIONS = dict(gamma=0.9, lam=0.5)  # gamma lambda > 0: Fast Q(lambda)'s own kernels
_warm: set[tuple[str, bool]] = set()  # (kernel module, with the step API) ready in this process

Learners = Iterable[str | tuple[str, Mapping[str, Any]]] | None


def variants(names: Iterable[str] | None = None) -> list[tuple[str, dict]]:
    """(learner name, options) for every kernel module of the learners `names` (all if
    None): each registry entry's variants, such as Fast Q(lambda)'s two rescales."""
    chosen = tuple(REGISTRY) if names is None else tuple(names)
    return [(name, dict(v)) for name in chosen for v in entry(name).variants]


def modules(learners: Learners = None) -> dict[str, tuple[str, dict]]:
    """The kernel modules `learners` run on, by name ("qlambda.learners.fast"), each with a
    (name, options) that selects it; none is imported."""
    found = {}
    for item in variants() if learners is None else learners:
        name, options = (item, {}) if isinstance(item, str) else (item[0], dict(item[1]))
        options = {**TINY_OPTIONS, **options}
        module = entry(name).kernel_module_name(options_of(name, **options))
        found.setdefault(f"{__package__}.learners.{module}", (name, options))
    return found


def warm_up(learners: Learners = None, *, step_api: bool = True,
            progress: Callable[[str], None] | None = None, load: bool = True) -> float:
    """Compile or load the kernels of `learners` (names, or (name, options) pairs; every
    learner if None): each one's whole-run kernel, and with step_api its step, replay,
    settle and the maze walk too. Returns the seconds spent compiling or waiting for
    another process's compile (0 when everything loaded); `progress` hears of either.
    ``load=False`` is for a process that only makes sure the disk cache holds them (a
    sweep's driver, whose actors load them): kernels already cached are not loaded here,
    and kernels a process marked as cached (_cache.marked) are not even asked numba about,
    so that such a process need not import numba at all."""
    names = {n: v for n, v in modules(learners).items() if (n, step_api) not in _warm}
    if not names or (not load and _cache.marked(names, step_api)):
        return 0.0
    from .jit import kernel_label  # numba from here on

    pending = {importlib.import_module(name): chosen for name, chosen in names.items()}
    if all(_cache.is_cached(fn) for m in pending for fn in _entry_points(m, step_api)):
        if load:  # loading: well under a second, no lock needed
            _exercise_all(pending, step_api)
        _cache.mark(names, step_api)
        return 0.0
    started = time.perf_counter()

    def waiting(pid: str) -> None:
        if progress:
            progress(f"waiting for process {pid}, which is compiling the kernels ...")

    with _cache.compile_lock(on_wait=waiting):
        if progress:
            progress("compiling kernels (once per code version): "
                     f"{', '.join(map(kernel_label, pending))}")
        _exercise_all(pending, step_api)
    _cache.mark(names, step_api)
    return time.perf_counter() - started


def _entry_points(module: ModuleType, step_api: bool) -> list:
    from . import loop

    built = loop.kernels(module)
    if not step_api:
        return [built.run_block]
    return [built.run_block, built.step, built.prepare, built.replay, module.settle, loop.walk]


def _exercise_all(pending, step_api: bool) -> None:
    from .jit import compiling
    from .learners.learner import Learner

    tiny = generate_maze(**TINY)
    for module, (name, options) in pending.items():
        with compiling(module):
            _exercise(Learner(name, tiny.n_states, tiny.n_actions, **options), tiny, step_api)
        _warm.add((module.__name__, False))
        if step_api:
            _warm.add((module.__name__, True))


def _exercise(learner, tiny, step_api: bool) -> None:
    """Call each kernel once, with the argument types of real use."""
    from . import loop
    from .experiment import Schedule, run_learner

    run_learner(learner, tiny, Schedule(steps=100, seed=0, monitor_every=50, final_window=50))
    if step_api:
        learner.update(0, 0, -1.0, 1, False, a_next=0)
        learner.values(0)
        learner.q_table()
        actions = np.zeros(4, dtype=np.int64)
        learner.replay(*loop.walk(tiny.next_state, tiny.start_state, tiny.goal_state,
                                  actions, -1.0, 10.0), next_actions=actions)
