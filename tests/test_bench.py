"""jobs.bench's pieces: the walk its updates-alone column replays is the maze's own
experience, the replay leaves a learner where its step API would, and a (tiny) measurement
reports every system in both columns with the checks the issue names. Timings themselves
are not asserted (they belong to the benchmark)."""

import io
import json

import numpy as np
import pytest

import qlambda
from jobs.ops import bench
from qlambda.experiment import random_walk

pytestmark = pytest.mark.slow  # a long end-to-end module: first in the queue (conftest.py)


@pytest.fixture(scope="module")
def maze():
    return qlambda.generate_maze(0, size=10, blocked=0.2, seed=1)


def test_the_walk_is_the_mazes_experience_with_trials_ending_at_the_goal(maze):
    states, actions, rewards, next_states, terminals = random_walk(maze, 20_000, seed=0)
    assert np.array_equal(next_states, maze.next_state[states, actions]), "a move off the maze"
    assert terminals.any(), "a 20,000-step walk on a 10x10 maze never reached the goal"
    assert np.array_equal(terminals, next_states == maze.goal_state)
    assert np.array_equal(rewards, np.where(terminals, 1000.0, -1.0))
    after_goal = states[1:][terminals[:-1]]
    assert (after_goal == maze.start_state).all(), "a trial did not restart at the start"
    continuing = ~terminals[:-1]
    assert np.array_equal(states[1:][continuing], next_states[:-1][continuing]), \
        "the walk jumped"


def test_the_timed_replay_leaves_the_learner_where_its_step_api_would(maze):
    walk = random_walk(maze, 25_000, seed=0)  # three blocks, the last one partial
    replayed = bench.bench_learner(maze, "fast", 0.9, 0.2)
    blocks = bench.time_updates(maze, "fast", 0.9, 0.2, walk)
    assert blocks.shape == (3,) and (blocks >= 0).all()
    replayed.replay(*walk)
    stepped = bench.bench_learner(maze, "fast", 0.9, 0.2)
    for s, a, r, s_next, terminal in zip(*walk, strict=True):
        stepped.update(s, a, r, s_next, terminal)
    assert np.array_equal(replayed.q_table(), stepped.q_table())


def test_a_measurement_reports_every_system_in_both_columns(monkeypatch):
    small = qlambda.generate_maze(0, size=10, blocked=0.2, seed=1)
    monkeypatch.setattr(bench.qlambda, "generate_maze", lambda *a, **k: small)
    rows = bench.measure(steps=20_000, repeat=1, naive_steps=10_000)
    labels = ["plain compiled loop", "Q-learning"] + [
        f"{name} Q({lam})" for name in ("Fast", "PW") for lam in bench.LAMBDAS] + ["naive Q(0.9)"]
    assert list(rows) == labels
    for label, row in rows.items():
        assert row["ns_per_step"] > 0, label
        if label == "plain compiled loop":
            assert row["alone_ns_per_step"] is None
        else:
            assert row["alone_ns_per_step"] > 0, label
    assert rows["naive Q(0.9)"]["steps"] == 10_000
    checks = bench.verdicts(rows)
    assert "Fast's extra updates alone / 1.7x budget" in checks
    assert checks["Fast's extra updates alone / 1.7x budget"]["ok"] == "report"
    out = io.StringIO()
    bench.print_report(rows, checks, out)
    printed = out.getvalue()
    assert "updates alone" in printed and "Fast Q(0.99)" in printed
    json.dumps({"systems": rows, "checks": checks})  # --json writes exactly this


def test_fewer_steps_than_the_issue_asks_for_are_refused():
    with pytest.raises(SystemExit):
        bench.main(["--steps", "999999"])


def test_the_beyond_measurement_reports_every_new_system_and_its_checks(monkeypatch):
    small = qlambda.generate_maze(0, size=10, blocked=0.2, seed=1)
    monkeypatch.setattr(bench.qlambda, "generate_maze", lambda *a, **k: small)
    rows = bench.measure_beyond(steps=20_000, repeat=1)
    for name in ("fast", *bench.BEYOND):
        for lam in bench.LAMBDAS:
            label = qlambda.learners.entry(name).system(lam)
            assert rows[label]["ns_per_step"] > 0, f"no time for {label}"
    for rate in bench.EXPLORATION:
        assert rows[f"Fast Watkins Q(0.95) @{rate:g}"]["ns_per_step"] > 0, rate
    checks = bench.verdicts_beyond(rows)
    assert "Watkins max/min across exploration (<= 1.2)" in checks, sorted(checks)
    assert sum("/ Q-learning" in k for k in checks) == 4, sorted(checks)
    bench.print_report(rows, checks, io.StringIO())
    json.dumps({"systems": rows, "checks": checks})


def test_the_scale_measurement_times_every_learner_at_every_size():
    rows = bench.measure_scale((6, 10), steps=5_000, naive_work=1_000_000)
    assert list(rows) == ["6x6", "10x10"], list(rows)
    for label, row in rows.items():
        for name in bench.SCALE_LEARNERS:
            assert row[name]["ns_per_step"] > 0, f"{label}: no time for {name}"
    assert rows["10x10"]["naive"]["steps"] == 2_500, "naive's steps follow its work budget"
    checks = bench.verdicts_scale(rows)
    out = io.StringIO()
    bench.print_scale(rows, checks, out)
    assert "Fast max/min across maze sizes" in out.getvalue()
    json.dumps({"scale": rows, "checks": checks})
