"""Hostile input, generated: whatever a user (or a script) puts on the command line -- wrong
types, out-of-range values, unknown keys, unparsable overrides, huge grids, a config dir with
broken YAML -- the sweep either plans a valid grid or exits 2 with one line on stderr, no
traceback, and nothing written (no store, no Hydra outputs). Checked in-process on the
parse/plan path (``parse_sweep`` and ``main --dry-run``), and a handful through a real
subprocess."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from conftest import assert_one_line_error, subprocess_env
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jobs import sweep as sweep_mod
from jobs.errors import UserError
from jobs.run.config import compose_config, load_sweep, resolve
from jobs.run.grid import parse_sweep
from jobs.vocab import EXIT_USAGE

FAST = settings(max_examples=60, deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
KEYS = ["maze.size", "maze.blocked", "maze.count", "maze.seed", "maze.start", "maze.goal",
        "run.steps", "run.gamma", "run.monitor_every", "run.final_window", "run.p_max_start",
        "run.goal_reward", "systems.lambdas", "systems.betas", "systems.cutoff",
        "systems.alpha0", "systems.trace", "systems.pairing", "systems.pw_rate",
        "systems.baseline", "systems.algorithms", "systems.extra", "seeds", "max_retries",
        "confirm", "rerun", "tracking.curve_every", "tracking.retry_timeout_s",
        "tracking.uri", "cluster.num_cpus", "cluster.inflight_per_worker", "cluster.address"]
UNKNOWN = ["bogus", "maze.colour", "+extra.key", "systems.baseline.lam", "run", "hydra.job.chdir",
           "++maze.walls", "~maze.size", "tracking.uri.scheme"]
NUMBERS = st.one_of(st.integers(-10**15, 10**15), st.integers(-3, 5000),
                    st.floats(allow_nan=True, allow_infinity=True))
WORDS = st.sampled_from(["null", "true", "false", "abc", "''", "[]", "{}", "[1,", "]", "{a:",
                         "${oc.env:QLAMBDA_NO_SUCH_VAR}", "${maze.size}", "${nope}", "nan",
                         "-inf", "1e400", "0x10", "1_000", "'5'", "q", "fast", "pw", "sarsa",
                         "http://", "sqlite:///", "local", "[[1,2],[3]]", "{algorithm: q}",
                         "range(0,100000)", "choice(1,2)", "interval(0,1)", "\\", "=", "a=b"])
TEXT = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=12)
SCALAR = st.one_of(NUMBERS.map(repr), WORDS, TEXT)
LISTS = st.lists(st.one_of(NUMBERS.map(repr), WORDS), max_size=4).map(
    lambda xs: "[" + ",".join(xs) + "]")
OVERRIDE = st.builds(lambda k, v: f"{k}={v}", st.sampled_from(KEYS + UNKNOWN),
                     st.one_of(SCALAR, LISTS))
ODD = st.sampled_from(["maze.size", "=1", "--", "-x", "experiment=", "experiment=nope",
                       "maze=nope", "seeds", "--config-dir", "--cfg=yaml", "+seeds=[1]"])


def check_cli(argv: list[str], capsys, cwd: Path) -> int:
    """main(argv): exit 0 with a plan and a silent stderr, or exit 2 with one line; either
    way nothing in the cwd."""
    code = sweep_mod.main(argv)
    out, err = capsys.readouterr()
    if code == 0:
        assert err.strip() == "", f"a valid sweep writes nothing on stderr: {argv}\n{err}"
        assert "nothing was started" in out, f"--dry-run printed its plan: {argv}"
    else:
        assert code == EXIT_USAGE, f"bad input exits {EXIT_USAGE}, not {code}: {argv}\n{err}"
        assert_one_line_error(err)
    assert list(cwd.iterdir()) == [], f"nothing may be written for {argv}: {list(cwd.iterdir())}"
    return code


@FAST
@given(overrides=st.lists(st.one_of(OVERRIDE, ODD), min_size=1, max_size=4))
def test_generated_overrides_plan_a_sweep_or_fail_in_one_line(overrides, capsys, monkeypatch):
    monkeypatch.delenv("QLAMBDA_DEBUG", raising=False)
    with tempfile.TemporaryDirectory() as tmp:
        monkeypatch.chdir(tmp)
        check_cli(["--dry-run", "experiment=smoke", *overrides], capsys, Path(tmp))


YAML = st.one_of(TEXT, st.sampled_from([
    "seeds: [1,\n", "a: b: c\n", "\t- x\n", "maze: {size: 12\n", "defaults:\n  - nope\n",
    "# @package _global_\nmaze:\n  size: abc\n", "!!python/object/apply:os.system [ls]\n",
    "---\n...\n---\n", "seeds: *x\n", "maze:\n  size: 12\n   blocked: 0.2\n",
    "# @package _global_\nseeds: [0, 1]\n", "# @package _global_\nbogus: 1\n",
    "# @package _global_\ndefaults:\n  - override /maze: nope\n", "key: ${oc.env:X\n",
    "# @package _global_\nmaze:\n  count: 100000\n", "[1, 2]\n", "null\n", ""]))


@FAST
@given(text=YAML)
def test_a_user_config_dir_with_broken_yaml_fails_in_one_line(text, capsys, monkeypatch):
    monkeypatch.delenv("QLAMBDA_DEBUG", raising=False)
    with tempfile.TemporaryDirectory() as conf, tempfile.TemporaryDirectory() as tmp:
        (Path(conf) / "experiment").mkdir()
        (Path(conf) / "experiment" / "mine.yaml").write_text(text, encoding="utf-8")
        monkeypatch.chdir(tmp)
        check_cli(["--dry-run", "--config-dir", conf, "experiment=mine"], capsys, Path(tmp))


# --- the validator itself, on resolved configs mutated at random -----------------------------
BASE = resolve(compose_config(["experiment=smoke"]))
PATHS = [("maze", k) for k in BASE["maze"]] + [("run", k) for k in BASE["run"]] + [
    ("systems", k) for k in BASE["systems"]] + [("tracking", k) for k in BASE["tracking"]] + [
    ("cluster", k) for k in BASE["cluster"]] + [(k,) for k in BASE] + [("maze", "walls"), ("x",)]
VALUES = st.recursive(
    st.one_of(st.none(), st.booleans(), NUMBERS, TEXT),
    lambda inner: st.one_of(st.lists(inner, max_size=3),
                            st.dictionaries(st.sampled_from(["algorithm", "lam", "beta", "x"]),
                                            inner, max_size=3)),
    max_leaves=6)


@settings(max_examples=300, deadline=None, database=None, derandomize=True)
@given(st.lists(st.tuples(st.sampled_from(PATHS), VALUES), min_size=1, max_size=3))
def test_mutated_configs_are_a_sweep_or_a_one_line_user_error(mutations):
    config = copy.deepcopy(BASE)
    for path, value in mutations:
        node = config
        for part in path[:-1]:
            if not isinstance(node.get(part), dict):
                node[part] = {}
            node = node[part]
        node[path[-1]] = value
    try:
        sweep = parse_sweep(config)
    except UserError as exc:
        assert "\n" not in str(exc) and str(exc).strip(), f"one line: {exc!r}"
        return
    assert 0 < len(sweep.specs) <= sweep.max_runs or sweep.confirm, "a grid within max_runs"


def test_a_huge_grid_asks_for_confirmation(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = check_cli(["--dry-run", "experiment=smoke", "maze.count=100000", "seeds=[0,1,2]"],
                     capsys, tmp_path)
    assert code == EXIT_USAGE
    with pytest.raises(UserError, match="confirm=true"):
        load_sweep(["experiment=smoke", "maze.count=5000", "max_runs=100"])


# --- a handful through the real command line ---------------------------------------------------
SUBPROCESS_CASES = [
    (["maze.size=abc"], [], "maze.size"),
    (["run.gamma=1.5"], [], "run.gamma"),
    (["systems.lambdas=[0.5,nan]"], [], "systems.lambdas"),
    (["maze.count=100000"], [], "confirm=true"),
    (["experiment=mine"], ["seeds: [1,\n"], "YAML"),
]


def test_hostile_input_through_real_subprocesses(tmp_path):
    procs = []
    for i, (args, yaml, needle) in enumerate(SUBPROCESS_CASES):
        cwd = tmp_path / f"case{i}"
        cwd.mkdir()
        extra = []
        if yaml:
            conf = tmp_path / f"conf{i}" / "experiment"
            conf.mkdir(parents=True)
            (conf / "mine.yaml").write_text(yaml[0])
            extra = ["--config-dir", str(conf.parent)]
        argv = [sys.executable, "-m", "jobs.sweep", "experiment=smoke", *extra, *args]
        procs.append((cwd, needle, subprocess.Popen(argv, cwd=cwd, env=subprocess_env(),
                                                    stdout=subprocess.PIPE,
                                                    stderr=subprocess.PIPE, text=True)))
    for cwd, needle, proc in procs:
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == EXIT_USAGE, f"{proc.args}: exit {proc.returncode}: {err}"
        assert_one_line_error(err, needle)
        assert out == "" and os.listdir(cwd) == [], f"{proc.args} wrote something"
