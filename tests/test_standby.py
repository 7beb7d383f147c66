"""The report's standby process (jobs/report/standby.py, standby_serve.py): from what the
sweep's process read, it builds the same report the sweep's own process would, without
importing MLflow; and a standby that is not ready, dies or answers nonsense only costs the
time it saved -- the sweep then builds the report itself."""

from __future__ import annotations

import dataclasses
import io
import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from conftest import SMOKE, subprocess_env

from jobs import sweep as sweep_mod
from jobs.report import results, table1
from jobs.report import standby as standby_mod
from jobs.report.standby import ReportFailed, Standby, StandbyLost
from jobs.run import sweep as driver
from jobs.run.config import load_sweep


def fake(script: str) -> Standby:
    """A Standby whose process is ``script`` (Python), on the same pipes as the real one."""
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
    return Standby(proc)


READY = 'import json, sys; print(json.dumps({"ready": True}), flush=True); sys.stdin.readline()\n'
PREPARED = {"a": "prepared report"}  # what a fake standby is handed: anything picklable


@pytest.fixture()
def recorded(ray_local, tmp_store):
    """A smoke sweep recorded without its report: the driver's Recorded of it."""
    done = {}
    sweep = load_sweep([*SMOKE, *tmp_store.overrides])
    assert driver.run_sweep(sweep, then=lambda recorded: done.update(it=recorded)) == 0
    return done["it"]


def test_the_standby_builds_the_report_the_sweep_would(recorded, tmp_path, monkeypatch):
    monkeypatch.setattr(standby_mod, "READY_WAIT_S", 120.0)  # nice 19 on a busy test host
    standby = Standby.start()
    assert standby is not None, "no standby on Linux"
    prepared = results.prepare(recorded.tracking_uri, recorded.experiment,
                               recorded.parent_run_id, out_dir=tmp_path / "standby")
    try:
        shown, view = standby.report(prepared)
    finally:
        standby.close()
    assert standby.proc.returncode == 0, f"the standby exited {standby.proc.returncode}"
    echo = io.StringIO()
    report = table1.report_for_sweep(recorded.tracking_uri, recorded.experiment,
                                     recorded.parent_run_id, out_dir=tmp_path / "here",
                                     echo=echo)
    expected = echo.getvalue().replace(str(tmp_path / "here"), str(tmp_path / "standby"))
    assert "claim" in expected, f"the report printed no claims:\n{expected}"
    assert shown + "\n" == expected, \
        f"the standby printed\n{shown}\n--- where the sweep prints\n{expected}"
    made = sorted(p.name for p in (tmp_path / "standby").iterdir())
    assert made == sorted(p.name for p in (tmp_path / "here").iterdir()), \
        f"the standby wrote {made}"
    for png in (name for name in made if name.endswith(".png")):  # there drawn half forked
        assert (tmp_path / "standby" / png).read_bytes() == \
            (tmp_path / "here" / png).read_bytes(), f"{png} differs from the one drawn here"
    here = table1.log_view(report)
    same = {k: here[k] for k in ("tracking_uri", "run_id", "tags", "metrics", "table")}
    assert {k: view[k] for k in same} == json_round_trip(same), \
        "the standby must hand back what logging the report here writes"
    assert sorted(Path(f).name for f in view["files"]) == made


def json_round_trip(value):
    return json.loads(json.dumps(value))


def test_the_report_wing_imports_no_mlflow():
    """The point of building in the standby from what the sweep read: MLflow (and pandas,
    which it imports) stay out of the standby's imports."""
    code = ("import sys, jobs.report.table1, jobs.report.beyond, jobs.report.scale; "
            "print(sorted(m for m in ('mlflow', 'pandas', 'sqlalchemy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=subprocess_env(), timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", f"the report wing imported {out.stdout.strip()}"


def test_a_standby_gets_ready_and_ends_with_its_sweep(monkeypatch):
    monkeypatch.setattr(standby_mod, "READY_WAIT_S", 120.0)  # nice 19 on a busy test host
    standby = Standby.start()
    assert standby is not None, "no standby on Linux"
    assert standby._wait_ready(), f"the standby did not get ready (exit {standby.proc.poll()})"
    started = time.monotonic()
    standby.close()  # the sweep ended without asking for a report
    assert standby.proc.returncode == 0, f"the standby exited {standby.proc.returncode}"
    assert time.monotonic() - started < 1.5, "a ready standby must end at once when closed"


def test_a_standby_whose_sweep_is_gone_before_it_is_ready_ends_quietly():
    proc = subprocess.run([sys.executable, "-m", "jobs.report.standby_serve"], input="",
                          capture_output=True, text=True, timeout=120, env=subprocess_env())
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "", f"nobody is listening, yet the standby printed {proc.stdout!r}"
    assert "Traceback" not in proc.stderr, proc.stderr


def test_a_standby_whose_imports_fail_is_not_ready(tmp_path):
    (tmp_path / "jobs").mkdir()  # a jobs package without the report wing
    (tmp_path / "jobs" / "__init__.py").write_text("")
    (tmp_path / "jobs" / "report").mkdir()
    (tmp_path / "jobs" / "report" / "__init__.py").write_text("")
    serve_src = Path(standby_mod.__file__).with_name("standby_serve.py")
    (tmp_path / "jobs" / "report" / "standby_serve.py").write_text(serve_src.read_text())
    (tmp_path / "jobs" / "cli.py").write_text("import sys\n"
                                              "def exit_fast(code):\n"
                                              "    sys.exit(code)\n")
    env = subprocess_env() | {"PYTHONPATH": str(tmp_path)}
    with subprocess.Popen([sys.executable, "-m", "jobs.report.standby_serve"], cwd=tmp_path,
                          stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True, env=env) as proc:  # stdin stays open: the sweep waits
        code = proc.wait(timeout=120)
        out, err = proc.stdout.read(), proc.stderr.read()
    assert code == 1, f"exit {code}: {err}"
    assert out == "", f"a standby whose imports failed said {out!r}"


def test_a_standby_that_is_not_ready_in_time_is_dropped(monkeypatch):
    monkeypatch.setattr(standby_mod, "READY_WAIT_S", 0.5)
    standby = fake("import time; time.sleep(60)")
    started = time.monotonic()
    with pytest.raises(StandbyLost, match="not ready"):
        standby.report(PREPARED)
    standby.close()
    assert time.monotonic() - started < 10, "a standby that is not ready must not be waited for"
    assert standby.proc.returncode is not None, "the standby must be stopped"


@pytest.mark.parametrize("answer", ["not json", "", '{"something": 1}'])
def test_a_standby_that_answers_nonsense_or_dies_once_asked_is_the_reports_failure(answer):
    """Not a reason to build the report again: the standby may have logged part of it."""
    standby = fake(READY + f"print({answer!r}, flush=True)")
    with pytest.raises(ReportFailed, match="the report's process"):
        standby.report(PREPARED)
    standby.close()
    assert standby.proc.returncode is not None, "the standby must be stopped"


def test_a_report_that_fails_in_the_standby_is_its_one_line():
    standby = fake(READY + 'print(json.dumps({"error": "no such run: abc"}), flush=True)')
    with pytest.raises(ReportFailed, match="no such run: abc"):
        standby.report(PREPARED)
    standby.close()


def test_the_sweep_builds_the_report_itself_when_its_standby_is_lost(recorded, monkeypatch,
                                                                     capsys):
    built, logged = [], []
    monkeypatch.setattr(table1, "built_for_the_sweep",
                        lambda prepared: built.append(prepared) or ("the table", {"v": 1}))
    monkeypatch.setattr(results, "log", logged.append)
    recorded = dataclasses.replace(recorded, sweep=dataclasses.replace(recorded.sweep,
                                                                       report=True),
                                   out=io.StringIO())
    lost = fake("import sys; sys.exit(1)")
    sweep_mod.report_step(recorded, lost)
    lost.close()
    assert len(built) == 1, "a lost standby's report must be built by the sweep"
    assert built[0].sweep.run_id == recorded.parent_run_id, built
    assert logged == [{"v": 1}], "the report built here must be logged"
    assert recorded.out.getvalue() == "the table\n", "what the report prints, once logged"

    failing = fake(READY + 'print(json.dumps({"error": "the store is gone"}), flush=True)')
    sweep_mod.report_step(recorded, failing)
    failing.close()
    err = capsys.readouterr().err
    assert "warning: the Table 1 report failed: the store is gone" in err, err
    assert len(built) == 1, "a report that failed in the standby is not built twice"
    assert len(logged) == 1, "nor logged"


class Given(Standby):
    """A standby handed to the command (as ``python -m jobs.sweep`` hands it the one it
    started first, EARLY_STANDBY): it notes when it was closed."""

    def __init__(self):
        super().__init__(subprocess.Popen([sys.executable, "-c", READY], stdin=subprocess.PIPE,
                                          stdout=subprocess.PIPE, text=True, bufsize=1))
        self.closed_while: str | None = None
        self.phase = "composing"

    def close(self) -> None:
        self.closed_while = self.closed_while or self.phase
        super().close()


@pytest.mark.parametrize("argv, wanted", [
    (["--help"], False), (["experiment=smoke", "--dry-run"], False),
    (SMOKE, False), (["experiment=smoke", "report=true"], True)])  # SMOKE: report=false
def test_the_commands_early_standby_serves_its_report_or_is_closed_first(argv, wanted,
                                                                        monkeypatch):
    """The command's standby, started before its imports, is the one its report gets; a
    command without a report closes it before any run starts (its imports would take CPU
    from the runs), and every command closes it by its end."""
    given, seen = Given(), {}

    def run_sweep(sweep, then):
        given.phase = "running"
        then("the recorded sweep")
        return 0

    monkeypatch.setattr(driver, "run_sweep", run_sweep)
    monkeypatch.setattr(sweep_mod, "report_step",
                        lambda done, standby=None: seen.update({"report's standby": standby}))
    monkeypatch.setattr(Standby, "start", classmethod(lambda cls: pytest.fail(
        "a second standby was started beside the one the command was given")))
    assert sweep_mod.main(argv, standby=given) == 0
    assert given.closed_while == ("running" if wanted else "composing"), given.closed_while
    if wanted:
        assert seen["report's standby"] is given, "the report went to another standby"
    assert given.proc.poll() is not None, "the standby outlived the command"


def test_the_command_leaves_no_standby_behind_when_it_answers_at_once():
    """``python -m jobs.sweep`` starts its standby first: --help and bad input end it too."""
    for args in (["--help"], ["experiment=nope"]):
        proc = subprocess.Popen([sys.executable, "-m", "jobs.sweep", *args],
                                env=subprocess_env(), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        children = []
        while proc.poll() is None:
            children = children or [p for p in Path("/proc").iterdir() if p.name.isdigit()
                                    and _parent(p) == proc.pid]
            time.sleep(0.01)
        proc.communicate()
        assert children, f"{args}: the command started no standby"
        time.sleep(0.5)
        alive = [p.name for p in children if p.exists()]
        assert not alive, f"{args}: its standby (pid {alive}) outlived the command"


def _parent(proc_dir: Path) -> int | None:
    try:
        return int((proc_dir / "stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return None
