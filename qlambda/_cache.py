"""Where numba caches the compiled kernels.

numba keys a cached function on its own source file only, so editing a learner would keep
serving the old kernel that inlined it (qlambda/loop.py did not change). The cache therefore
lives in a folder named after a hash of every source file of the package: any change to the
core compiles afresh, and unchanged code loads in well under a second. A NUMBA_CACHE_DIR set
by the user is left alone.
"""

import hashlib
import os
import pathlib

import numba


def _source_hash() -> str:
    root = pathlib.Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def configure() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    folder = pathlib.Path(__file__).resolve().parent / "__pycache__" / f"kernels-{_source_hash()}"
    numba.config.CACHE_DIR = str(folder)


configure()  # on import, before any module of the package defines a compiled function
