"""Under CI=true, the programs the end-to-end tests need must be there: a missing Chromium
(tests/test_table1.py renders the report), chromium-driver (tests/test_mlflow_ui.py drives
Chromium with it) or PostgreSQL (tests/test_nightly_wiring.py backs MLflow with it) fails the
run here, instead of the tests that need them skipping and CI going green without them.
Elsewhere (a laptop without them) these checks skip."""

from __future__ import annotations

import glob
import os
import shutil
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(os.environ.get("CI") != "true",
                                reason="only under CI=true (.ci/run installs these)")


def postgres_bin() -> Path | None:
    """Where initdb and postgres are, found as tests/test_nightly_wiring.py finds them."""
    for folder in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True):
        if Path(folder, "initdb").exists() and Path(folder, "postgres").exists():
            return Path(folder)
    if shutil.which("initdb") and shutil.which("postgres"):
        return Path(shutil.which("postgres")).parent
    return None


def test_chromium_is_installed():
    assert shutil.which("chromium") or shutil.which("chromium-browser"), (
        "CI=true but no chromium on PATH: apt-get install -y chromium")


def test_chromium_driver_is_installed():
    assert shutil.which("chromedriver"), (
        "CI=true but no chromedriver on PATH (tests/test_mlflow_ui.py drives Chromium with it): "
        "apt-get install -y chromium-driver")


def test_postgresql_server_is_installed():
    assert postgres_bin() is not None, (
        "CI=true but no PostgreSQL server binaries (initdb, postgres): apt-get install -y "
        "postgresql")
