"""Where numba caches the compiled kernels.

numba keys a cached function on its own source file only, so editing a learner would keep
serving the old kernel that inlined it (qlambda/loop.py did not change). The cache therefore
lives in a folder named after a hash of every source file of the package: any change to the
core compiles afresh, and unchanged code loads in well under a second. A NUMBA_CACHE_DIR set
by the user is left alone.

Every edit of the core leaves a folder behind (~1.6 MB each), so the folders of all but the
KEPT most recently imported source versions are removed: switching between a few branches
recompiles nothing, and the folder does not grow without end.
"""

import hashlib
import os
import pathlib
import shutil

import numba

KEPT = 4


def _source_hash() -> str:
    root = pathlib.Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _last_imported(folder: pathlib.Path) -> float:
    try:
        return folder.stat().st_mtime
    except FileNotFoundError:  # removed meanwhile by another process
        return 0.0


def prune(folder: pathlib.Path, kept: int = KEPT) -> None:
    """Mark folder as just imported; remove all but the `kept` latest kernels-* beside it."""
    folder.mkdir(parents=True, exist_ok=True)
    os.utime(folder)
    siblings = sorted(folder.parent.glob("kernels-*"), key=_last_imported, reverse=True)
    for old in siblings[kept:]:
        if old != folder:
            shutil.rmtree(old, ignore_errors=True)


def configure() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    folder = pathlib.Path(__file__).resolve().parent / "__pycache__" / f"kernels-{_source_hash()}"
    numba.config.CACHE_DIR = str(folder)
    try:
        prune(folder)
    except OSError:  # a read-only install: numba copes with the cache itself
        pass


configure()  # on import, before any module of the package defines a compiled function
