"""jobs.report.results without a store: which runs a table may average, how rows are told apart,
and which grid points it must report as missing."""

from __future__ import annotations

from jobs import vocab
from jobs.report import results
from jobs.report.results import Point, RecordedSweep

SWEEP = RecordedSweep(tracking_uri="sqlite:///x", experiment_id="1", experiment_name="qlambda",
              run_id="parent", run_name="p", status="FINISHED", start_time=0,
              tags={vocab.TAG_CODE_VERSION: "v1", vocab.TAG_RESULTS_VERSION: "1"},
              params={vocab.P_RUNS: "4"})


def point(run_id, algorithm="fast", lam=0.9, beta=0.2, maze=0, seed=0, *, status="FINISHED",
          code="v1", results_version="1", key=None, start=0, reused=False) -> Point:
    system = vocab.system_name(algorithm, lam)
    params = {"algorithm": algorithm, "lam": str(lam), "beta": str(beta), "gamma": "0.99",
              "maze_index": str(maze), "seed": str(seed), "steps": "1000"}
    metrics = {vocab.M_FINAL: 1.0, vocab.M_TOTAL: 2.0, vocab.M_CPU: 0.1}
    return Point(run_id=run_id, status=status, system=system, row=system, algorithm=algorithm,
                 lam=lam, beta=beta, maze_index=maze, seed=seed,
                 run_key=key or f"{algorithm}{lam}{beta}{maze}{seed}", code_version=code,
                 results_version=results_version, start_time=start, params=params,
                 metrics=metrics, reused=reused)


def test_rows_are_split_by_a_setting_that_varies_within_a_system():
    points = [point("a", beta=0.2), point("b", beta=0.3), point("c", "q", 0.0, 0.0)]
    rows = {p.run_id: p.row for p in results.label_rows(points)}
    assert rows == {"a": "Fast Q(0.9), β=0.2", "b": "Fast Q(0.9), β=0.3", "c": "Q-learning"}


def test_a_system_with_one_setting_keeps_the_papers_name():
    points = [point("a", maze=0), point("b", maze=1)]
    assert {p.row for p in results.label_rows(points)} == {"Fast Q(0.9)"}


def test_only_finished_runs_of_the_sweeps_versions_are_averaged():
    points = [point("ok"), point("failed", maze=1, status="FAILED"),
              point("running", maze=2, status="RUNNING"),
              point("old-code", maze=3, code="v0"), point("old-meaning", maze=4,
                                                          results_version="0")]
    chosen = results.select(points, SWEEP)
    assert [p.run_id for p in chosen.included] == ["ok"]
    reasons = {e.point.run_id: e.reason for e in chosen.excluded}
    assert reasons["failed"].startswith("FAILED") and reasons["running"].startswith("RUNNING")
    assert reasons["old-code"].startswith("other code version: v0")
    assert reasons["old-meaning"].startswith("other results version: 0")
    assert chosen.partial and chosen.expected == 4


def test_a_run_the_sweep_reused_counts_even_from_older_code():
    chosen = results.select([point("reused", code="v0", reused=True)], SWEEP)
    assert [p.run_id for p in chosen.included] == ["reused"]
    assert chosen.code_versions() == {"v0": 1} and len(chosen.reused) == 1


def test_a_run_without_a_table_metric_is_incomplete():
    broken = point("broken")
    del broken.metrics[vocab.M_CPU]
    chosen = results.select([broken], SWEEP)
    assert not chosen.included
    assert chosen.excluded[0].reason == f"incomplete: no metric {vocab.M_CPU}"


def test_of_two_runs_with_one_key_the_newer_counts():
    chosen = results.select([point("new", key="k", start=2), point("old", key="k", start=1)],
                            SWEEP)
    assert [p.run_id for p in chosen.included] == ["new"]
    assert chosen.excluded[0].point.run_id == "old"
    assert chosen.excluded[0].reason.startswith("duplicate")


def test_missing_points_are_the_holes_in_the_grid():
    points = [point("a", "q", 0.0, 0.0, maze=0), point("b", "q", 0.0, 0.0, maze=1),
              point("c", maze=0)]
    assert results.missing_points(results.label_rows(points)) == ["Fast Q(0.9), maze 1, seed 0"]


def test_a_sweep_that_says_nothing_about_its_size_is_complete_when_nothing_is_left_out():
    sweep = RecordedSweep(**{**SWEEP.__dict__, "params": {}})
    chosen = results.select([point("a")], sweep)
    assert not chosen.partial and chosen.expected is None


def test_a_failed_attempt_of_a_point_that_has_a_finished_run_is_listed_not_a_gap():
    sweep = RecordedSweep(**{**SWEEP.__dict__, "params": {vocab.P_RUNS: "1"}})
    chosen = results.select([point("failed", key="k", status="FAILED"), point("ok", key="k")],
                            sweep)
    assert [p.run_id for p in chosen.included] == ["ok"]
    assert chosen.excluded[0].superseded and not chosen.gaps
    assert not chosen.partial, "every grid point has a run in the table"
