"""Where numba caches the compiled kernels, and who may compile them.

numba's own cache lives beside each source file (or under NUMBA_CACHE_DIR) in a folder named
after a hash of the file's absolute path, and checks each file's content. So a fresh clone,
a copy shipped to a Ray node and a site-packages install each compiled from scratch, and a
read-only site-packages could not cache at all. Here the kernels of qlambda's own functions
are cached by content only:

- the folder is ``<root>/kernels-<hash of every source file of the package>``: any change to
  the core compiles afresh (a kernel inlines helpers of other files, which numba's per-file
  check would miss), and the same code reuses the same kernels wherever it is installed;
- inside it, each module's kernels are under the module's path in the package, not its
  absolute path on disk;
- the root is ``$QLAMBDA_KERNEL_CACHE``, else ``$NUMBA_CACHE_DIR/qlambda``, else the user's
  cache folder (``platformdirs``: ``~/.cache/qlambda`` on Linux), writable for any install.

numba still keys each entry on the function's bytecode, the argument types, numba's version
and the CPU, so a cache copied to another kind of machine recompiles rather than misleads.
The folders of all but the KEPT most recently imported source versions are removed.
Functions outside the package are left to numba's own locators.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import pathlib
import shutil
from collections.abc import Callable
from contextlib import contextmanager

import platformdirs
from numba.core import caching

KEPT = 4
PACKAGE = pathlib.Path(__file__).resolve().parent


def source_hash() -> str:
    digest = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        digest.update(path.relative_to(PACKAGE).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def root() -> pathlib.Path:
    if os.environ.get("QLAMBDA_KERNEL_CACHE"):
        return pathlib.Path(os.environ["QLAMBDA_KERNEL_CACHE"])
    if os.environ.get("NUMBA_CACHE_DIR"):
        return pathlib.Path(os.environ["NUMBA_CACHE_DIR"]) / "qlambda"
    return pathlib.Path(platformdirs.user_cache_dir("qlambda", appauthor=False))


_FOLDER: pathlib.Path | None = None


def folder() -> pathlib.Path:
    """This source version's kernel folder."""
    global _FOLDER
    if _FOLDER is None:
        _FOLDER = root() / f"kernels-{source_hash()}"
    return _FOLDER


class PackageLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """numba's locator for qlambda's functions: the source version's folder, then the
    module's path inside the package (numba's mixin supplies the content stamp)."""

    def __init__(self, py_func, py_file, inside):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(folder() / "qlambda" / inside)

    def get_cache_path(self):
        return self._cache_path

    @classmethod
    def from_function(cls, py_func, py_file):
        try:
            inside = pathlib.Path(py_file).resolve().parent.relative_to(PACKAGE)
        except ValueError:
            return None  # not ours
        locator = cls(py_func, py_file, inside)
        try:
            locator.ensure_cache_path()
        except OSError:  # unwritable: numba's other locators take it
            return None
        return locator


def is_cached(dispatcher) -> bool:
    """Whether numba's disk cache holds a compiled version of `dispatcher` for this machine."""
    try:  # numba's index of a function holds one entry per (types, machine, code, closure)
        cache = dispatcher._cache
        index = cache._cache_file._load_index()
        _, machine, code = cache._index_key(None, dispatcher.targetctx.codegen())
    except (AttributeError, OSError, EOFError, ValueError):
        return False
    # the closures of loop.kernels share one index (one qualname): match this one's code
    return any(key[1:] == (machine, code) for key in index)


@contextmanager
def compile_lock(on_wait: Callable[[str], None] | None = None):
    """One compiling process at a time per source version: an exclusive lock on a file in
    its folder. The holder's pid is in the file, for the message of a process that waits."""
    try:
        here = folder()
        here.mkdir(parents=True, exist_ok=True)
        handle = open(here / "compile.lock", "a+")
    except OSError:  # an unwritable cache: numba caches elsewhere or not at all, unlocked
        yield
        return
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            if on_wait:
                on_wait(handle.read().strip() or "?")
            fcntl.flock(handle, fcntl.LOCK_EX)
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _last_imported(path: pathlib.Path) -> float:
    try:
        return path.stat().st_mtime
    except FileNotFoundError:  # removed meanwhile by another process
        return 0.0


def prune(current: pathlib.Path, kept: int = KEPT) -> None:
    """Mark `current` as just imported; remove all but the `kept` latest kernels-* beside it."""
    current.mkdir(parents=True, exist_ok=True)
    os.utime(current)
    siblings = sorted(current.parent.glob("kernels-*"), key=_last_imported, reverse=True)
    for old in siblings[kept:]:
        if old != current:
            shutil.rmtree(old, ignore_errors=True)


def configure() -> None:
    if PackageLocator not in caching.CacheImpl._locator_classes:
        caching.CacheImpl._locator_classes.insert(0, PackageLocator)
    try:
        prune(folder())
    except OSError:  # an unwritable root: numba falls back to its own cache locations
        pass


configure()  # on import, before any module of the package defines a compiled function
