"""The report's standby process (jobs/report/standby.py, standby_serve.py): it builds the
same report the sweep's own process would, and a standby that is not ready, dies or answers
nonsense only costs the time it saved -- the sweep then builds the report itself."""

from __future__ import annotations

import dataclasses
import io
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import SMOKE, subprocess_env

from jobs import sweep as sweep_mod
from jobs.report import standby as standby_mod
from jobs.report import table1
from jobs.report.standby import ReportFailed, Standby, StandbyLost
from jobs.run import sweep as driver
from jobs.run.config import load_sweep


def fake(script: str) -> Standby:
    """A Standby whose process is ``script`` (Python), on the same pipes as the real one."""
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
    return Standby(proc)


READY = 'import json, sys; print(json.dumps({"ready": True}), flush=True); sys.stdin.readline()\n'


@pytest.fixture()
def recorded(ray_local, tmp_store):
    """A smoke sweep recorded without its report: the driver's Recorded of it."""
    done = {}
    sweep = load_sweep([*SMOKE, *tmp_store.overrides])
    assert driver.run_sweep(sweep, then=lambda recorded: done.update(it=recorded)) == 0
    return done["it"]


def test_the_standby_builds_the_report_the_sweep_would(recorded, tmp_path):
    standby = Standby.start()
    assert standby is not None, "no standby on Linux"
    try:
        shown = standby.report(recorded.tracking_uri, recorded.experiment,
                               recorded.parent_run_id, tmp_path / "standby")
    finally:
        standby.close()
    assert standby.proc.returncode == 0, f"the standby exited {standby.proc.returncode}"
    echo = io.StringIO()
    table1.report_for_sweep(recorded.tracking_uri, recorded.experiment,
                            recorded.parent_run_id, out_dir=tmp_path / "here", echo=echo)
    expected = echo.getvalue().replace(str(tmp_path / "here"), str(tmp_path / "standby"))
    assert "claim" in expected, f"the report printed no claims:\n{expected}"
    assert shown == expected, \
        f"the standby printed\n{shown}\n--- where the sweep prints\n{expected}"
    made = sorted(p.name for p in (tmp_path / "standby").iterdir())
    assert made == sorted(p.name for p in (tmp_path / "here").iterdir()), \
        f"the standby wrote {made}"


def test_the_standby_process_is_ready_then_ends_quietly_without_a_request():
    proc = subprocess.run([sys.executable, "-m", "jobs.report.standby_serve"], input="",
                          capture_output=True, text=True, timeout=120, env=subprocess_env())
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == '{"ready": true}\n', f"the standby printed {proc.stdout!r}"
    assert proc.stderr == "", f"the standby printed on stderr: {proc.stderr}"


def test_a_standby_that_is_not_ready_in_time_is_dropped(monkeypatch):
    monkeypatch.setattr(standby_mod, "READY_WAIT_S", 0.5)
    standby = fake("import time; time.sleep(60)")
    started = time.monotonic()
    with pytest.raises(StandbyLost, match="not ready"):
        standby.report("sqlite:///x.db", "qlambda", "run", Path("out"))
    standby.close()
    assert time.monotonic() - started < 10, "a standby that is not ready must not be waited for"
    assert standby.proc.returncode is not None, "the standby must be stopped"


@pytest.mark.parametrize("answer", ["not json", "", '{"something": 1}'])
def test_a_standby_that_answers_nonsense_or_dies_is_dropped(answer):
    standby = fake(READY + f"print({answer!r}, flush=True)")
    with pytest.raises(StandbyLost):
        standby.report("sqlite:///x.db", "qlambda", "run", Path("out"))
    standby.close()


def test_a_report_that_fails_in_the_standby_is_its_one_line():
    standby = fake(READY + 'print(json.dumps({"error": "no such run: abc"}), flush=True)')
    with pytest.raises(ReportFailed, match="no such run: abc"):
        standby.report("sqlite:///x.db", "qlambda", "abc", Path("out"))
    standby.close()


def test_the_sweep_builds_the_report_itself_when_its_standby_is_lost(recorded, monkeypatch,
                                                                     capsys):
    built = []
    monkeypatch.setattr(table1, "report_for_sweep",
                        lambda *args, **kwargs: built.append((args, kwargs)))
    recorded = dataclasses.replace(recorded, sweep=dataclasses.replace(recorded.sweep,
                                                                       report=True))
    lost = fake("import sys; sys.exit(1)")
    sweep_mod.report_step(recorded, lost)
    lost.close()
    assert len(built) == 1, "a lost standby's report must be built by the sweep"
    assert built[0][0][2] == recorded.parent_run_id, built

    failing = fake(READY + 'print(json.dumps({"error": "the store is gone"}), flush=True)')
    sweep_mod.report_step(recorded, failing)
    failing.close()
    err = capsys.readouterr().err
    assert "warning: the Table 1 report failed: the store is gone" in err, err
    assert len(built) == 1, "a report that failed in the standby is not built twice"
