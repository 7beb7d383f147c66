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
import functools
import hashlib
import os
import pathlib
import platform
import shutil
import sys
from collections.abc import Callable, Iterable
from contextlib import contextmanager

import platformdirs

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


# --- marks: what the cache holds, as a process that compiled or loaded it wrote down ------
# A sweep's driver only makes sure the cache holds its kernels (its actors load them). numba
# can tell, but importing numba to ask costs the driver most of a second of CPU; a mark
# tells without it. A mark that is wrong after all (numba's files removed by hand) costs a
# compile in the actor that loads them, under the same lock, not a wrong result.

@functools.cache  # fixed for a process's life; a sweep's driver asks for it at each check
def machine_stamp() -> str:
    """What numba's cache entries depend on besides the source (the folder's name holds its
    hash, and numba stamps each file by its content): numba's, llvmlite's and Python's
    versions and the CPU."""
    from importlib import metadata

    parts = [sys.version, platform.machine(), _cpu()]
    for dist in ("numba", "llvmlite"):
        try:
            parts.append(metadata.version(dist))
        except metadata.PackageNotFoundError:
            parts.append("-")
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as info:
            return "".join(sorted({line for line in info
                                   if line.startswith(("model name", "flags"))}))
    except OSError:
        return platform.processor()


def _mark(module_name: str, step_api: bool) -> pathlib.Path:
    return folder() / "marks" / f"{module_name}.{'step' if step_api else 'run'}"


def marked(module_names: Iterable[str], step_api: bool) -> bool:
    """Whether the kernels of every module in `module_names` (with the step API's if
    `step_api`) were compiled or loaded from this folder by a process on this machine, with
    this numba and these source files. Reads files only: no numba."""
    apis = (True,) if step_api else (False, True)  # the step API's warm-up holds the run's
    try:
        stamp = machine_stamp()
        return all(any(_read(_mark(name, api)) == stamp for api in apis)
                   for name in module_names)
    except OSError:
        return False


def _read(path: pathlib.Path) -> str | None:
    try:
        return path.read_text()
    except FileNotFoundError:
        return None


def mark(module_names: Iterable[str], step_api: bool) -> None:
    """Mark the kernels of `module_names` as in the cache (see marked)."""
    try:
        stamp = machine_stamp()
        for name in module_names:
            path = _mark(name, step_api)
            if _read(path) == stamp:
                continue  # marked already (each actor loads the kernels a driver marked)
            path.parent.mkdir(parents=True, exist_ok=True)
            fresh = path.with_name(f"{path.name}.{os.getpid()}")
            fresh.write_text(stamp)
            os.replace(fresh, path)  # whole or not at all, for a reader in another process
    except OSError:  # an unwritable cache: the next check asks numba
        pass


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
    """Put PackageLocator first among numba's cache locators (jit.py does, before any kernel
    module defines a compiled function) and mark this source version's folder as used."""
    from numba.core import caching

    from ._locator import PackageLocator

    if PackageLocator not in caching.CacheImpl._locator_classes:
        caching.CacheImpl._locator_classes.insert(0, PackageLocator)
    try:
        prune(folder())
    except OSError:  # an unwritable root: numba falls back to its own cache locations
        pass
