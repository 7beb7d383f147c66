"""The kernel cache (qlambda/_cache.py): keyed by the package's content, so any install of the
same code reuses the kernels another compiled; an unwritable cache breaks nothing; processes
that meet a compile in progress wait for it and load its kernels; old versions are pruned.

The subprocesses import a copy of the package in a tmp folder (an "install"), never this
checkout, with a kernel cache of their own: nothing is written outside tmp, and the copy is
not changed by edits to the checkout while a test runs.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import stop_group, subprocess_env, wait_for

import qlambda
from qlambda import _cache

# Compiles (or loads) Q-learning's whole-run kernel, the smallest, and says how: numba's own
# count of cache hits and misses for that kernel, and warm_up's seconds spent compiling.
PROBE = """
import json, sys, time
LOAD = True
started = time.perf_counter()
import qlambda
from qlambda import loop
from qlambda.learners import q
spent = qlambda.warm_up([("q", {})], step_api=False, load=LOAD,
                        progress=lambda line: print(line, file=sys.stderr, flush=True))
run_block = loop.kernels(q).run_block
print(json.dumps(dict(
    package=qlambda.__file__, spent=spent, seconds=time.perf_counter() - started,
    hits=sum(run_block.stats.cache_hits.values()),
    misses=sum(run_block.stats.cache_misses.values()),
    cache=str(run_block.stats.cache_path))))
"""

# A short run of the paper's loop, after the warm-up a sweep's worker does.
RUN = """
import json, sys
import qlambda
spent = qlambda.warm_up([("q", {})], step_api=False)
maze = qlambda.generate_maze(0, size=6, blocked=0.2, seed=3)
result = qlambda.run_one(maze, "q", steps=2000, seed=1, monitor_every=1000, final_window=1000)
print(json.dumps(dict(package=qlambda.__file__, goals=result.goals,
                      total=result.total_performance)))
"""


# What a sweep's driver does: make sure the cache holds Q-learning's whole-run kernel, without
# loading it; and whether that imported numba.
CHECK = """
import json, sys
import qlambda
spent = qlambda.warm_up([("q", {})], step_api=False, load=False)
print(json.dumps(dict(package=qlambda.__file__, spent=spent, numba="numba" in sys.modules)))
"""


def install(site: Path, mtime: float | None = None) -> Path:
    """A copy of the package in `site`, as a clone or `pip install` writes it: new files with
    their own modification times (`mtime`, if given, for every file), no __pycache__."""
    shutil.copytree(_cache.PACKAGE, site / "qlambda", copy_function=shutil.copy,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    if mtime is not None:
        for path in (site / "qlambda").rglob("*"):
            os.utime(path, (mtime, mtime))
    return site


def env_for(site: Path, cache: Path, tmp: Path) -> dict[str, str]:
    """Only the copy in `site` on the path; the kernels in `cache`; numba's own cache (for
    anything our locator declines) under tmp too."""
    return subprocess_env(PYTHONPATH=str(site), QLAMBDA_KERNEL_CACHE=str(cache),
                          NUMBA_CACHE_DIR=str(tmp / "numba-cache"))


def run_python(script: str, site: Path, cache: Path, tmp: Path, what: str) -> dict:
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp, capture_output=True,
                          text=True, timeout=300, env=env_for(site, cache, tmp))
    assert done.returncode == 0, (f"{what}: exit {done.returncode}\n--- stdout\n{done.stdout}"
                                  f"\n--- stderr\n{done.stderr[-4000:]}")
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert Path(report["package"]).is_relative_to(site), (
        f"{what} imported {report['package']}, not the copy in {site}")
    report["stderr"] = done.stderr
    return report


# --- one cache for every install of the same code -------------------------------------------


def test_a_second_install_of_the_same_code_loads_the_kernels_the_first_compiled(tmp_path):
    cache = tmp_path / "kernels"
    first = install(tmp_path / "site-a")
    second = install(tmp_path / "site-b", mtime=1e9)  # other paths, other times, same code

    cold = run_python(PROBE, first, cache, tmp_path, "the first install")
    assert cold["misses"] >= 1 and cold["spent"] > 0, (
        f"the first install found q's kernel in a fresh cache: {cold}")
    assert Path(cold["cache"]).is_relative_to(cache), (
        f"q's kernel was cached in {cold['cache']}, not under QLAMBDA_KERNEL_CACHE={cache}")

    warm = run_python(PROBE, second, cache, tmp_path, "the second install")
    assert warm["misses"] == 0 and warm["hits"] >= 1, (
        f"criterion: numba's cache hits/misses of q's run_block in the second install, "
        f"expected >= 1 hit and 0 misses, got {warm['hits']} and {warm['misses']}: it "
        f"compiled again instead of loading the first install's kernel (first took "
        f"{cold['seconds']:.1f} s, second {warm['seconds']:.1f} s)\n{warm['stderr']}")
    assert warm["spent"] == 0.0, f"warm_up reports {warm['spent']:.2f} s compiling on a hit"
    assert warm["cache"] == cold["cache"], "the two installs use different kernel folders"
    # a sweep's driver only makes sure the cache holds the kernels: it does not load them
    check = run_python(PROBE.replace("LOAD = True", "LOAD = False"), second, cache, tmp_path,
                       "a check without loading")
    assert (check["hits"], check["misses"], check["spent"]) == (0, 0, 0.0), (
        f"warm_up(load=False) on a warm cache loaded or compiled q's kernel: {check}")
    for site in (first, second):
        written = [str(p) for p in site.rglob("*") if p.suffix in (".nbi", ".nbc")]
        assert not written, f"kernels were written into the install {site}: {written[:5]}"


def test_a_drivers_check_of_a_marked_cache_imports_no_numba_and_a_foreign_mark_asks_it(
        tmp_path):
    cache = tmp_path / "kernels"
    site = install(tmp_path / "site")
    cold = run_python(CHECK, site, cache, tmp_path, "the check on a fresh cache")
    assert cold["spent"] > 0 and cold["numba"], f"a fresh cache was not compiled: {cold}"
    warm = run_python(CHECK, site, cache, tmp_path, "the check after a compile")
    assert (warm["spent"], warm["numba"]) == (0.0, False), (
        f"the check of a cache its compile marked imported numba (or compiled): {warm}")
    marks = list(cache.glob("kernels-*/marks/qlambda.learners.q.run"))
    assert len(marks) == 1, f"expected one mark of q's kernel, found {marks}"
    marks[0].write_text("another machine or numba")
    foreign = run_python(CHECK, site, cache, tmp_path, "the check under a foreign mark")
    assert (foreign["spent"], foreign["numba"]) == (0.0, True), (
        f"a mark of another machine was trusted, or the cached kernel compiled again: "
        f"{foreign}")
    again = run_python(CHECK, site, cache, tmp_path, "the check after numba said cached")
    assert not again["numba"], f"numba's answer was not marked for the next check: {again}"


def test_the_kernel_folder_is_keyed_by_content_not_path_or_time(tmp_path, monkeypatch):
    a = install(tmp_path / "a") / "qlambda"
    b = install(tmp_path / "b", mtime=1e9) / "qlambda"
    monkeypatch.setattr(_cache, "PACKAGE", a)
    of_a = _cache.source_hash()
    monkeypatch.setattr(_cache, "PACKAGE", b)
    assert _cache.source_hash() == of_a, "two copies of the same code hash differently"
    with (b / "loop.py").open("a") as source:
        source.write("\n# a change to the core\n")
    assert _cache.source_hash() != of_a, "an edited source file keeps the old kernel folder"


def test_the_cache_root_is_chosen_qlambda_then_numba_then_the_user_cache(monkeypatch,
                                                                          tmp_path):
    monkeypatch.setenv("QLAMBDA_KERNEL_CACHE", str(tmp_path / "ours"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert _cache.root() == tmp_path / "ours"
    monkeypatch.delenv("QLAMBDA_KERNEL_CACHE")
    assert _cache.root() == tmp_path / "numba" / "qlambda"
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert _cache.root() == tmp_path / "xdg" / "qlambda", (
        f"without either variable the root is {_cache.root()}, not the user cache folder")


# --- an unwritable cache ----------------------------------------------------------------


def unwritable_root(tmp_path: Path, kind: str) -> Path:
    if kind == "under a file":  # refused to anyone, root included
        (tmp_path / "a-file").write_text("not a folder\n")
        return tmp_path / "a-file" / "kernels"
    if os.geteuid() == 0:
        pytest.skip("root writes into a read-only folder")
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o500)
    return folder


@pytest.mark.parametrize("kind", ["under a file", "a read-only folder"])
def test_an_unwritable_cache_root_breaks_nothing(tmp_path, kind):
    site = install(tmp_path / "site")
    root = unwritable_root(tmp_path, kind)
    try:
        report = run_python(RUN, site, root, tmp_path,
                            f"warm-up and a run with the cache root {kind}")
    finally:
        if root.exists():
            root.chmod(0o700)
    maze = qlambda.generate_maze(0, size=6, blocked=0.2, seed=3)
    here = qlambda.run_one(maze, "q", steps=2000, seed=1, monitor_every=1000,
                           final_window=1000)
    assert (report["goals"], report["total"]) == (here.goals, here.total_performance), (
        f"the run without a cache differs from this process's: {report}")


# --- a compile in progress: wait, then load --------------------------------------------


def test_processes_meeting_a_compile_wait_for_the_lock_and_load_its_kernels(tmp_path,
                                                                            monkeypatch):
    """The test holds the compile lock of the copy's kernel folder while two processes start
    (so both find the kernels missing and a compile in progress, whatever the machine's
    load), then lets go: one of them compiles, the other waits for it and loads."""
    site = install(tmp_path / "site")
    cache = tmp_path / "kernels"
    logs = [tmp_path / f"process-{i}.err" for i in range(2)]
    handles = [log.open("w") for log in logs]
    procs: list[subprocess.Popen] = []
    try:
        with monkeypatch.context() as patch:
            patch.setattr(_cache, "PACKAGE", site / "qlambda")
            patch.setattr(_cache, "_FOLDER", None)
            patch.setenv("QLAMBDA_KERNEL_CACHE", str(cache))
            with _cache.compile_lock():
                for handle in handles:
                    procs.append(subprocess.Popen(
                        [sys.executable, "-c", PROBE], cwd=tmp_path, text=True,
                        env=env_for(site, cache, tmp_path), stdout=subprocess.PIPE,
                        stderr=handle, start_new_session=True))
                waiting = f"waiting for process {os.getpid()}"
                wait_for(lambda: all(waiting in log.read_text() for log in logs), 120,
                         f"both processes to report {waiting!r} (stderr: "
                         f"{[log.read_text()[-2000:] for log in logs]})")
        reports = []
        for proc, log in zip(procs, logs, strict=True):
            out, _ = proc.communicate(timeout=240)
            assert proc.returncode == 0, f"exit {proc.returncode}\n{log.read_text()[-4000:]}"
            reports.append(json.loads(out.strip().splitlines()[-1]))
    finally:
        for proc in procs:
            stop_group(proc, timeout=5)
        for handle in handles:
            handle.close()
    compiled = [r for r in reports if r["misses"]]
    loaded = [r for r in reports if not r["misses"] and r["hits"]]
    assert len(compiled) == 1 and len(loaded) == 1, (
        f"criterion: numba's cache misses/hits of q's run_block in each process; expected "
        f"one to compile (misses) and the other to load it (hits, no misses), got "
        f"{[(r['hits'], r['misses']) for r in reports]}\n"
        f"{[log.read_text()[-2000:] for log in logs]}")


# --- pruning -------------------------------------------------------------------------------


def test_prune_keeps_the_latest_imported_kernel_folders_and_nothing_else_is_touched(tmp_path):
    folders = [tmp_path / f"kernels-{i:016x}" for i in range(7)]
    for age, folder in enumerate(folders):  # folders[0] the oldest
        (folder / "index").mkdir(parents=True)
        os.utime(folder, (1e9 + age, 1e9 + age))
    other = tmp_path / "figure2-cache"
    other.mkdir()
    current = folders[0]  # the oldest, now imported again

    _cache.prune(current, kept=3)

    left = sorted(p.name for p in tmp_path.iterdir())
    expected = sorted([current.name, folders[6].name, folders[5].name, other.name])
    assert left == expected, f"after pruning to 3: {left}, expected {expected}"


def test_prune_creates_the_folder_of_a_new_source_version(tmp_path):
    folder = tmp_path / "cache-root" / "kernels-new"
    _cache.prune(folder, _cache.KEPT)
    assert folder.is_dir(), "the new version's kernel folder was not created"
