"""The command line: --cfg, --dry-run, --help, and bad input -- one line on stderr, a non-zero
exit, no traceback, and nothing written (no store, no Hydra outputs in the cwd)."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest
from conftest import SMOKE, assert_one_line_error, free_port, run_cli, subprocess_env

from jobs import sweep as sweep_mod
from jobs.vocab import EXIT_USAGE

BAD_INPUT = [
    (["foo=1"], ["foo"]),
    (["maze.sizee=3"], ["maze.sizee", "size"]),
    (["experiment=nope"], ["experiment=nope", "smoke", "table1"]),
    (["maze=nope"], ["maze=nope"]),
    (["systems.lambdas=[1.5]"], ["systems.lambdas", "1.5"]),
    (["systems.lambdas=[0.9]", "systems.betas=[0.2,0.3]"], ["systems.betas"]),
    (["seeds=[]"], ["empty"]),
    (["maze.count=0"], ["empty"]),
    (["run.steps=0"], ["run.steps"]),
    (["run.steps=-1"], ["run.steps"]),
    (["seeds=[0,"], ["seeds=[0,"]),
    (["seeds=${oc.env:QLAMBDA_NO_SUCH_VAR}"], ["QLAMBDA_NO_SUCH_VAR"]),
    (["--bogus"], ["--bogus"]),
    (["--cfg", "yaml"], ["--cfg"]),
]


@pytest.mark.parametrize("args, needles", BAD_INPUT, ids=[" ".join(a) for a, _ in BAD_INPUT])
def test_bad_input_is_one_line_and_writes_nothing(args, needles, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("QLAMBDA_DEBUG", raising=False)
    code = sweep_mod.main(["experiment=smoke", *args])
    err = capsys.readouterr().err
    assert code == EXIT_USAGE, f"bad input must exit {EXIT_USAGE}, got {code}: {err}"
    assert_one_line_error(err, *needles)
    assert list(tmp_path.iterdir()) == [], "a rejected sweep must write nothing in the cwd"


def test_unreachable_tracking_server_is_reported_before_anything_starts(tmp_path, capsys,
                                                                         monkeypatch):
    monkeypatch.chdir(tmp_path)
    uri = f"http://127.0.0.1:{free_port()}"
    code = sweep_mod.main([*SMOKE, f"tracking.uri={uri}", "tracking.timeout_s=2"])
    err = capsys.readouterr().err
    assert code == EXIT_USAGE
    assert_one_line_error(err, "tracking.uri", uri)
    assert list(tmp_path.iterdir()) == [], "nothing may be written for an unreachable store"


@pytest.fixture
def silent_port():
    """A port that accepts connections and never says a word (a hung or foreign service)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


@pytest.mark.parametrize("address", ["127.0.0.1:{free}", "ray://127.0.0.1:{free}",
                                     "127.0.0.1:{silent}"])
def test_cluster_that_does_not_answer_is_reported(address, tmp_path, capsys, monkeypatch,
                                                  silent_port):
    monkeypatch.chdir(tmp_path)
    address = address.format(free=free_port(), silent=silent_port)
    code = sweep_mod.main([*SMOKE, f"cluster.address={address}",
                           "cluster.connect_timeout_s=2"])
    err = capsys.readouterr().err
    assert code == EXIT_USAGE, err
    assert_one_line_error(err, "cluster.address", "does not answer")
    assert list(tmp_path.iterdir()) == [], "no store may be created for a dead cluster"


def test_bad_input_through_the_real_command_line(tmp_path):
    proc = run_cli(["experiment=smoke", "bogus.key=1"], cwd=tmp_path)
    assert proc.returncode == EXIT_USAGE, proc.stderr
    assert_one_line_error(proc.stderr, "bogus")
    assert proc.stdout == ""
    assert list(tmp_path.iterdir()) == [], "Hydra must not create outputs/ or .hydra/ in the cwd"


def test_debug_shows_the_traceback(tmp_path):
    for args, env in (([*SMOKE, "run.steps=0", "debug=true"], subprocess_env()),
                      ([*SMOKE, "run.steps=0"], subprocess_env(QLAMBDA_DEBUG="1"))):
        proc = run_cli(args, cwd=tmp_path, env=env)
        assert proc.returncode == EXIT_USAGE
        assert "Traceback" in proc.stderr, f"debug must show the traceback: {proc.stderr}"
        assert "run.steps" in proc.stderr.splitlines()[-1]


def test_cfg_job_prints_the_resolved_grid_and_starts_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert sweep_mod.main(["--cfg", "job", "experiment=smoke", "seeds=[0,1]"]) == 0
    out = capsys.readouterr().out
    assert "preset: smoke" in out and "steps: 20000" in out, "the resolved config"
    assert "# 12 runs: 2 maze(s) x 3 system(s)" in out, "and the size of the grid"
    assert "hydra:" not in out, "--cfg job shows the job's config, not Hydra's"
    assert sweep_mod.main(["--cfg", "hydra", "experiment=smoke"]) == 0
    assert "chdir: false" in capsys.readouterr().out
    assert sweep_mod.main(["--cfg", "all", "experiment=smoke"]) == 0
    out = capsys.readouterr().out
    assert "preset: smoke" in out and "hydra:" in out and "# 6 runs" in out
    assert list(tmp_path.iterdir()) == []


def test_default_is_table1(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert sweep_mod.main(["--cfg", "job"]) == 0
    out = capsys.readouterr().out
    assert "# 220 runs: 20 maze(s) x 11 system(s)" in out
    for name in ("Q-learning", "Fast Q(0.95)", "PW Q(0.99)"):
        assert name in out


def test_dry_run_lists_runs_and_starts_none(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert sweep_mod.main(["--dry-run", "experiment=smoke"]) == 0
    out = capsys.readouterr().out.splitlines()
    starts = [ln for ln in out if ln.startswith("start ")]
    assert len(starts) == 6 and "Q-learning maze 0 seed 0" in starts[0]
    assert "6 to start, 0 to skip" in out[-1]
    assert list(tmp_path.iterdir()) == [], "a dry run must not create the store"


def test_help(capsys):
    assert sweep_mod.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "experiment=smoke" in out and "--dry-run" in out


def test_user_config_dir_adds_presets(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    mine = tmp_path / "myconf" / "experiment"
    mine.mkdir(parents=True)
    (mine / "mine.yaml").write_text("# @package _global_\ndefaults:\n  - smoke\n  - _self_\n"
                                    "preset: mine\nseeds: [7]\n")
    assert sweep_mod.main(["--config-dir", str(tmp_path / "myconf"), "experiment=mine",
                           "--cfg", "job"]) == 0
    out = capsys.readouterr().out
    assert "preset: mine" in out and "# 6 runs" in out
    (mine / "broken.yaml").write_text("seeds: [1,\n")
    code = sweep_mod.main(["--config-dir", str(tmp_path / "myconf"), "experiment=broken"])
    assert code == EXIT_USAGE
    assert_one_line_error(capsys.readouterr().err, "YAML")


def test_the_command_exits_normally_under_a_profiler(tmp_path):
    """The sweep skips the last garbage collection at exit (jobs.cli.exit_fast), and nothing
    else: cProfile and coverage write their data at exit."""
    out = tmp_path / "sweep.prof"
    proc = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(out), "-m",
                           "jobs.sweep", "--help"], cwd=tmp_path, env=subprocess_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert out.is_file() and out.stat().st_size > 0, "cProfile wrote no profile"
