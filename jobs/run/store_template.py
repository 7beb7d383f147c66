"""A fresh SQLite store copied from a template: MLflow's migrations run once per version.

MLflow makes every new SQLite store by running all its schema migrations (alembic): 2.2 CPU-s
here, paid by each new sweep directory and each test's store, and at a sweep's start on the
critical path once a lean local Ray is up in 1.5 s. What they leave is the same file every
time but for one row: the Default experiment, whose artifact location depends on where the
store is made. So the first store made under a set of versions (MLflow, SQLAlchemy, alembic)
is migrated as before and kept, without that row and in rollback-journal mode, as a template
in the user's cache (``$QLAMBDA_STORE_CACHE``, else platformdirs' ``~/.cache/qlambda``,
folder ``mlflow-stores``). A later store starts as a copy of it, finished as MLflow would
finish it (the Default experiment added: jobs.run.liteclient.open_fresh_copy) without
importing MLflow. A template whose schema is not the installed MLflow's (``current``: its
revision against the head of MLflow's migration scripts), or that does not open, is removed
and the store migrated as before.

tests/test_store_template.py checks that a store from the template holds what a migrated
one holds.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import os
import re
import shutil
import sqlite3
import tempfile
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

import platformdirs

DEFAULT_EXPERIMENT_ID = 0  # MLflow's "Default": made by the store when missing


def cache_dir() -> Path:
    """Where templates are kept: $QLAMBDA_STORE_CACHE, else the user's cache folder."""
    own = os.environ.get("QLAMBDA_STORE_CACHE")
    if own:
        return Path(own)
    return Path(platformdirs.user_cache_dir("qlambda", appauthor=False)) / "mlflow-stores"


def template_path() -> Path:
    """The template of the installed versions: another version makes another template."""
    versions = "-".join(f"{name}{_version(name)}" for name in ("mlflow", "sqlalchemy", "alembic"))
    return cache_dir() / f"{versions}.db"


def make_store(fresh: Path, open_store: Callable[[Path], None],
               open_copy: Callable[[Path], None] | None = None) -> None:
    """A new store at ``fresh`` (a path where nothing is): a copy of the template, opened by
    ``open_copy`` (default ``open_store``; it adds the Default experiment), or, with no
    usable template, made by ``open_store`` from nothing (MLflow's migrations) and kept as
    the template. Both close their connections before they return."""
    template = template_path()
    if template.is_file() and not current(template):
        with contextlib.suppress(OSError):  # an empty file, another program's database,
            template.unlink()  # another schema
    if template.is_file():
        try:
            shutil.copyfile(template, fresh)
            (open_copy or open_store)(fresh)
            return
        except Exception:  # noqa: BLE001 - a broken or foreign template: migrate instead
            remove_sqlite(fresh)
            with contextlib.suppress(OSError):
                template.unlink()
    open_store(fresh)
    with contextlib.suppress(OSError, sqlite3.Error):  # a cache we cannot write: no template
        keep_as_template(fresh, template)


def keep_as_template(store: Path, template: Path) -> None:
    """Save a just-migrated, closed ``store`` as ``template``, atomically (two processes
    saving at once: the last rename wins, and both files are whole)."""
    template.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(prefix=f"{template.name}.", suffix=".part",
                                    dir=template.parent)  # unique even across containers
    os.close(handle)
    partial = Path(name)
    try:
        shutil.copyfile(store, partial)
        con = sqlite3.connect(partial)
        try:
            with con:
                con.execute("DELETE FROM experiments WHERE experiment_id = ?",
                            (DEFAULT_EXPERIMENT_ID,))
            con.execute("PRAGMA journal_mode=DELETE")  # the store's own mode is set per copy
        finally:
            con.close()
        os.replace(partial, template)
    finally:
        remove_sqlite(partial)


def revision(path: Path) -> str | None:
    """The migration revision of the SQLite store ``path`` (None: none, or not a store)."""
    try:
        con = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True, timeout=20)
        try:
            rows = con.execute("SELECT version_num FROM alembic_version").fetchall()
            return rows[0][0] if len(rows) == 1 else None
        finally:
            con.close()
    except sqlite3.Error:
        return None


_REVISION = re.compile(r"^(down_revision|revision)\s*=\s*(.+)$", re.MULTILINE)


@functools.cache
def head_revision() -> str | None:
    """The revision the installed MLflow migrates a store to, read from its migration scripts
    without importing it: the one revision no other revises (None: no MLflow, or not one)."""
    spec = importlib.util.find_spec("mlflow")  # a top-level package: found, not imported
    if spec is None or not spec.submodule_search_locations:
        return None
    folder = Path(list(spec.submodule_search_locations)[0]) / "store" / "db_migrations" / \
        "versions"
    revisions, revised = set(), set()
    for script in folder.glob("*.py"):
        for name, value in _REVISION.findall(script.read_text(encoding="utf-8")):
            found = set(re.findall(r"['\"](\w+)['\"]", value))
            (revisions if name == "revision" else revised).update(found)
    heads = revisions - revised
    return heads.pop() if len(heads) == 1 else None


def current(path: Path) -> bool:
    """Is the SQLite store ``path`` at the installed MLflow's schema?"""
    head = head_revision()
    return head is not None and revision(path) == head


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "none"


def remove_sqlite(path: Path) -> None:
    """The SQLite file ``path`` and its WAL and shared-memory files, where they are."""
    for part in (path, path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm")):
        part.unlink(missing_ok=True)
