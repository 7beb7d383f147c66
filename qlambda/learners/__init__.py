"""The learners: the registry (read without numba) and make_learner (the compiled kernels).

``from qlambda.learners import REGISTRY`` imports the registry only; ``Learner``,
``make_learner`` and the kernel modules (``qlambda.learners.fast``, ...) are imported when
first used, and with them numba.
"""

import importlib

from .registry import COMMON, OPTIONS, REGISTRY, TRACES, entry, options_of

NAMES = tuple(REGISTRY)
_COMPILED = {"Learner", "make_learner"}  # in .learner


def __getattr__(name: str):
    if name in _COMPILED:
        from . import learner
        return getattr(learner, name)
    if name.startswith("_"):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    try:  # a kernel module (qlambda.learners.fast): as after `import qlambda.learners.fast`
        return importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":
            raise
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None


__all__ = ["COMMON", "Learner", "NAMES", "OPTIONS", "REGISTRY", "TRACES", "entry",
           "make_learner", "options_of"]
