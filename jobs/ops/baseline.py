"""An earlier version of the core, importable beside this one, for timing the two
interleaved in one process (``python -m jobs.bench --baseline REV``).

The package at git revision REV is extracted once into the user's cache folder as
``qlambda_baseline`` (the core's imports are relative, so it runs under another name) and
kept there, so its kernels compile once and then load from that version's own cache.
"""

from __future__ import annotations

import importlib
import io
import subprocess
import sys
import tarfile
from pathlib import Path
from types import ModuleType

import platformdirs

REPO = Path(__file__).resolve().parents[2]
NAME = "qlambda_baseline"


class BaselineError(RuntimeError):
    pass


def load(rev: str) -> ModuleType:
    """The qlambda package of git revision `rev`, imported as qlambda_baseline."""
    commit = _git("rev-parse", "--short", f"{rev}^{{commit}}").decode().strip()
    home = Path(platformdirs.user_cache_dir("qlambda", appauthor=False)) / f"baseline-{commit}"
    if not (home / NAME / "__init__.py").exists():
        archive = _git("archive", "--format=tar", commit, "qlambda")
        home.mkdir(parents=True, exist_ok=True)
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(home, filter="data")
        (home / "qlambda").rename(home / NAME)
    if NAME in sys.modules:
        return sys.modules[NAME]
    sys.path.insert(0, str(home))
    try:
        return importlib.import_module(NAME)
    finally:
        sys.path.remove(str(home))


def _git(*args: str) -> bytes:
    try:
        return subprocess.run(["git", "-C", str(REPO), *args], check=True,
                              capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError) as error:
        detail = getattr(error, "stderr", b"") or b""
        raise BaselineError(f"git {' '.join(args)}: {detail.decode().strip() or error}") from None
