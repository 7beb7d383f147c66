"""Where a result came from: git commit, package versions, host.

Collected once per sweep in the driver and recorded on the parent run (tags, params and a
``provenance.json`` artifact) and, compactly, on every child run.
"""

from __future__ import annotations

import functools
import os
import platform
import socket
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

import qlambda

REPO_DIR = Path(__file__).resolve().parent.parent  # the checkout holding jobs/ and qlambda/
PACKAGES = ("qlambda", "numpy", "numba", "ray", "mlflow", "hydra-core", "omegaconf", "tqdm")


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(REPO_DIR), *args], capture_output=True,
                             text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


@functools.cache
def git_commit() -> str:
    """The commit of the checkout the code runs from; "unknown" outside a git checkout."""
    return _git("rev-parse", "--verify", "-q", "HEAD") or "unknown"


@functools.cache
def git_dirty() -> bool:
    status = _git("status", "--porcelain", "--untracked-files=no")
    return bool(status)


def package_version(name: str) -> str:
    """The installed version of distribution ``name``, or "absent"."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "absent"


@functools.cache
def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        version = package_version(name)
        versions[name] = _module_version(name) if version == "absent" else version
    return versions


def _module_version(name: str) -> str:
    try:  # e.g. qlambda imported from a checkout that is not pip-installed
        module = __import__(name.replace("-", "_").replace("hydra_core", "hydra"))
        return str(getattr(module, "__version__", "unknown"))
    except ImportError:
        return "absent"


def code_version() -> str:
    """qlambda's version + commit, "-dirty" when tracked files differ from it."""
    commit = git_commit()
    suffix = "" if commit == "unknown" else f"+g{commit[:12]}" + ("-dirty" if git_dirty() else "")
    return f"{qlambda.__version__}{suffix}"


def packages_line() -> str:
    """All versions in one short string: fits a tag on every child run."""
    return " ".join(f"{k}={v}" for k, v in package_versions().items())


def host_info() -> dict[str, Any]:
    return {"host": socket.gethostname(), "platform": platform.platform(),
            "cpus": os.cpu_count(), "pid": os.getpid(), "python": sys.executable}


def provenance() -> dict[str, Any]:
    return {"git_commit": git_commit(), "git_dirty": git_dirty(), "code_version": code_version(),
            "packages": package_versions(), "host": host_info(), "argv": sys.argv}
