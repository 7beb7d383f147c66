"""How the core compiles: three numba decorators, named once.

Every compiled function is cached on disk (qlambda/_cache.py says where) and uses numpy's
error model (a division by zero gives inf, never a Python exception), so a helper runs the
same in a whole-run kernel and when the step API calls it from Python.

- ``inlined``: a helper of the hot step. numba types and compiles it once, and LLVM inlines
  it wherever it is called (``forceinline``: LLVM's alwaysinline). The step pays no call,
  and a kernel's compile does not retype the helper's body: numba's own
  ``inline="always"`` inlines at its IR level, retyping every inlined body in every
  caller, which made one kernel take minutes to compile (docs/performance.md).
- ``small_inlined``: a few lines that every step runs (the action selection, its random
  numbers, V(s), alpha_k, Q-learning's update): inlined at numba's IR level after all,
  which measured about 1 ns a step faster than LLVM's inlining of the same code
  (docs/performance.md) and, for so little code, costs no compile time to speak of.
- ``compiled``: a function called rarely (a trial end, a settle): a real call.
- ``kernel``: an entry point called from Python that allocates nothing, so it runs without
  numba's reference counting (``_nrt=False``).
"""

from contextlib import contextmanager

import numba
from numba import njit
from numba.core import errors

from . import _cache
from .errors import KernelCompileError  # noqa: F401 - raised here (compiling)

# numba's cache for this package: every kernel module imports this one before it defines a
# compiled function
_cache.configure()

inlined = njit(cache=True, error_model="numpy", forceinline=True)
small_inlined = njit(cache=True, error_model="numpy", inline="always")
compiled = njit(cache=True, error_model="numpy")
kernel = njit(cache=True, error_model="numpy", _nrt=False)


def kernel_label(module) -> str:
    """A learner kernel module's short name, as messages give it: "fast"."""
    return module.__name__.rsplit(".", 1)[-1]


@contextmanager
def compiling(module):
    """Turn a numba compile error inside into KernelCompileError: one line naming numba and
    the kernels of the learner module."""
    label = kernel_label(module)
    try:
        yield
    except errors.NumbaError as error:
        lines = str(error).strip().splitlines()
        raise KernelCompileError(f"numba {numba.__version__} could not compile the {label} "
                                 f"kernel: {lines[0] if lines else type(error).__name__}"
                                 ) from error
